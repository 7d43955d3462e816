"""``pfnav live``'s latency at 200 Hz (#25): a simulated drive's IMU (200 Hz, pfnav's
generic CSV lines) and its receiver (5 Hz UBX NAV-PVT, each frame sent 50 ms after its
epoch, as a receiver computes and sends it) served in real time on two local TCP ports,
fused by ``pfnav live`` with the EKF and with banks of 20 and 100 navigators; prints the
latency from each IMU sample's arrival to its output sent (median, 99th percentile, the
worst) and how many times faster than real time the filter runs (the margin).

    python benchmarks/live_latency.py [--duration 90] [--filters ekf,rbpf:20,rbpf:100]

Each filter takes the drive's length in wall time (it is real time)."""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from _common import PY

from pfnav.io.fixes import read_fixes
from pfnav.io.ubx import pvt_frames

RECEIVER_LATENCY_S = 0.05


def serve(items: list[tuple[float, bytes]], t0: float) -> tuple[socket.socket, threading.Thread]:
    """A local port that sends each (data time [s], bytes) when its time comes (the data's
    first instant at wall time ``t0``-relative start, set when the client connects)."""
    srv = socket.create_server(("127.0.0.1", 0))

    def run() -> None:
        conn, _ = srv.accept()
        start = time.perf_counter()
        with conn:
            for t, b in items:
                wait = start + (t - t0) - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                conn.sendall(b)
        srv.close()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return srv, th


def one(sim: Path, flt: str, out: Path) -> dict:
    lines = (sim / "imu.csv").read_bytes().splitlines(keepends=True)[1:]
    imu = [(float(ln.split(b",", 1)[0]), ln) for ln in lines]
    fx = read_fixes(sim / "gnss.pos", "auto")
    gnss = [(float(t) + RECEIVER_LATENCY_S, fr) for t, fr in zip(fx.t, pvt_frames(fx), strict=True)]
    t0 = imu[0][0]
    s_imu, _ = serve(imu, t0)
    s_gnss, _ = serve(gnss, t0)
    method, _, n = flt.partition(":")
    cmd = [*PY, "live", "--config", sim / "config.toml",
           "--imu", f"tcp://127.0.0.1:{s_imu.getsockname()[1]}",
           "--gnss", f"tcp://127.0.0.1:{s_gnss.getsockname()[1]}", "--filter", method,
           "--start-window", "30", "--reconnect-s", "1", "--out", out, "--no-figures",
           "--truth", sim / "truth.pos"]  # fmt: skip
    if n:
        cmd += ["--particles", n]
    r = subprocess.run(list(map(str, cmd)), capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(r.stderr.strip().splitlines()[-1])
    return json.loads((out / "summary.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--filters", default="ekf,rbpf:20,rbpf:100")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "sim.toml").write_text(
            f"[simulation3d]\nimu_rate_hz = 200.0\ngnss_rate_hz = 5.0\nduration_s = {a.duration}\n"
        )
        subprocess.run(
            [
                *PY,
                "simulate",
                "--model",
                "strapdown",
                "--config",
                tmp / "sim.toml",
                "--seed",
                "3",
                "--out",
                tmp / "sim",
            ],
            check=True,
            capture_output=True,
        )
        print(
            f"a {a.duration:g} s simulated drive: IMU 200 Hz (period 5 ms), fixes 5 Hz "
            f"sent {RECEIVER_LATENCY_S * 1000:g} ms after their epochs; TCP on loopback"
        )
        print(
            f"{'filter':<12} {'median':>8} {'p99':>8} {'worst':>8}  {'outputs':>7}  "
            f"{'margin':>7}  {'catch-up':>8}  RMSE"
        )
        for flt in a.filters.split(","):
            s = one(tmp / "sim", flt, tmp / flt.replace(":", "-"))
            lv, lat = s["live"], s["live"]["latency_ms"]
            print(
                f"{flt:<12} {lat['median']:7.2f}ms {lat['p99']:7.2f}ms {lat['max']:7.2f}ms "
                f"{lat['outputs']:8d}  {lv['real_time_margin']:6.0f}x  "
                f"{lv['start_catch_up_s']:7.2f}s  {s['rmse_position_m']:.3f} m",
                flush=True,
            )


if __name__ == "__main__":
    main()
