"""``pfnav live`` and the causal run (#25): the block-by-block filter against one call over
the same samples, the live solution against ``pfnav run --live-start`` (a replayed file, and
the walk's real receiver stream and IMU over local TCP sockets and a pseudo-terminal, with
garbage injected and a connection dropped), the NMEA it serves read back by pynmea2, and the
silences it reports."""

from __future__ import annotations

import csv
import json
import os
import pty
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pynmea2
import pytest
from cli_inprocess import pfnav_inprocess
from conftest import require_data

from pfnav.config import load_config
from pfnav.evaluate.outages import Outage
from pfnav.io.imu_logs import read_imu_log
from pfnav.pipeline import causal
from pfnav.pipeline.types import RunRequest

ROOT = Path(__file__).resolve().parents[1]
PY = [sys.executable, "-m", "pfnav.cli"]
WINDOW = "30"  # s: the start's window (the walk starts walking at 11.5 s)


def _pfnav(*args) -> subprocess.CompletedProcess:
    """``pfnav live`` as a process of its own: its stream threads, its SIGINT handler."""
    return subprocess.run([*PY, *map(str, args)], capture_output=True, text=True)


def _run(*args):
    """``pfnav run`` (and ``simulate``), which start no thread and touch no signal: in this
    process."""
    return pfnav_inprocess(*args)


def _same(a: Path, b: Path) -> bool:
    """Two files byte for byte (a bool: pytest's diff of two large byte strings takes
    minutes); where they differ, the first differing line is printed."""
    x, y = a.read_bytes(), b.read_bytes()
    if x != y:
        for i, (p, q) in enumerate(zip(x.splitlines(), y.splitlines(), strict=False)):
            if p != q:
                print(f"{a.name} line {i + 1}:\n  {p[:200]!r}\n  {q[:200]!r}")
                break
        print(f"lines: {len(x.splitlines())} and {len(y.splitlines())}")
    return x == y


def _rows(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path) as fh:
        r = csv.reader(fh)
        head = next(r)
        return head, np.array([[float(x) if x else np.nan for x in row] for row in r])


@pytest.fixture(scope="module")
def walk():
    return {
        "imu": require_data("walk0827/imu_1730.csv"),
        "ubx": require_data("walk0827/gnss_1730.ubx"),
        "pos": require_data("walk0827/gnss_1730_sf.pos"),
        "cfg": ROOT / "examples" / "walk0827.toml",
    }


# --- the causal run cut into blocks -------------------------------------------------------
def _feed(run, imu, fx, step: int | None):
    """Feed a causal run the samples in time order, ``step`` IMU samples a block (None:
    all at once), the fixes up to each block's last sample before it."""
    if step is None:
        run.add_imu(imu.t, imu.f_m_s2, imu.w_rad_s)
        run.add_fixes(fx)
        run.advance()
        return run.finish()[0]
    j = 0
    for a in range(0, len(imu), step):
        b = min(a + step, len(imu))
        jj = int(np.searchsorted(fx.t, imu.t[b - 1], side="right"))
        if jj > j:
            m = np.zeros(len(fx), bool)
            m[j:jj] = True
            run.add_fixes(fx.select(m))
            j = jj
        run.add_imu(imu.t[a:b], imu.f_m_s2[a:b], imu.w_rad_s[a:b])
        run.advance()
    if j < len(fx):
        m = np.zeros(len(fx), bool)
        m[j:] = True
        run.add_fixes(fx.select(m))
    return run.finish()[0]


@pytest.mark.parametrize(("method", "steps"), [("ekf", (1, 7)), ("rbpf", (7,))])
def test_the_causal_run_does_not_depend_on_how_the_samples_are_cut(walk, method, steps):
    """One sample a block, seven, or all at once: the same solution to the last digit (the
    kernel carries its whole loop state between calls; every per-sample step of the causal
    start is a function of the sample and the ones before)."""
    cfg = load_config(walk["cfg"], {"filter.particles": 20} if method == "rbpf" else None)
    req = RunRequest(walk["imu"], walk["pos"], None, "strapdown", method, [Outage(60.0, 15.0)],
                     live_start=30.0)  # fmt: skip
    imu, ti, fx = causal.read_records(cfg, req)
    whole = _feed(causal.new_run(cfg, req, imu, ti), imu, fx, None)
    assert whole.t.size > 2000 and whole.counts["gnss_used"] > 400
    for step in steps:
        cut = _feed(causal.new_run(cfg, req, imu, ti), imu, fx, step)
        for name in ("t", "llh", "vel_ned", "rpy", "std", "cov_ne", "ess", "bias_gyro"):
            np.testing.assert_array_equal(getattr(cut, name), getattr(whole, name), err_msg=name)
        assert cut.counts == whole.counts


# --- a replayed file ----------------------------------------------------------------------
def test_live_replay_of_a_file_is_the_runs_solution(walk, tmp_path):
    """``pfnav live`` replaying the walk's files writes the solution ``pfnav run
    --live-start`` writes, byte for byte; the start decided from 30 s is not the whole
    log's, and the difference is bounded (the summary says which start it took)."""
    common = ["--config", walk["cfg"], "--imu", walk["imu"], "--gnss", walk["pos"],
              "--outage", "60:15", "--no-figures"]  # fmt: skip
    r = _run("run", *common, "--model", "strapdown", "--live-start", WINDOW,
            "--out", tmp_path / "run", "--truth", walk["pos"])  # fmt: skip
    assert r.returncode == 0, r.stderr
    lv = _pfnav("live", *common, "--start-window", WINDOW, "--out", tmp_path / "live",
                "--truth", walk["pos"])  # fmt: skip
    assert lv.returncode == 0, lv.stderr
    assert _same(tmp_path / "run" / "solution.csv", tmp_path / "live" / "solution.csv")
    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert s["live_start"]["window_s"] == 30.0 and s["live"]["outputs"] > 2000
    # the whole log's start against the first 30 s: metres apart at most, both honest
    full = _run("run", *common, "--model", "strapdown", "--out", tmp_path / "full",
               "--truth", walk["pos"])  # fmt: skip
    assert full.returncode == 0, full.stderr
    f = json.loads((tmp_path / "full" / "summary.json").read_text())
    assert s["rmse_position_m"] < 1.0 and f["rmse_position_m"] < 1.0
    assert 0.90 <= s["coverage_95_position"] <= 0.99


# --- streams: TCP, a pseudo-terminal, garbage, a dropped connection, NMEA read back -------
class _Feeder(threading.Thread):
    """A test's receiver or IMU: listens on a local port and, once ``go`` is set, sends
    ``chunks`` to the client that connected; after ``drop_after`` chunks it closes that
    connection and sends the rest to the next one (pfnav's reconnection)."""

    def __init__(self, chunks: list[bytes], go: threading.Event, drop_after: int | None = None):
        super().__init__(daemon=True)
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.chunks, self.go, self.drop_after = chunks, go, drop_after
        self.connections = 0

    def run(self) -> None:
        i = 0
        while i < len(self.chunks):
            conn, _ = self.srv.accept()
            self.connections += 1
            self.go.wait(60)
            with conn:
                while i < len(self.chunks):
                    conn.sendall(self.chunks[i])
                    i += 1
                    if self.drop_after is not None and i == self.drop_after:
                        self.drop_after = None
                        break
        self.srv.close()


def _imu_lines(imu) -> list[bytes]:
    lines = [b"t,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z\n"]
    for k in range(imu.t.size):
        v = (imu.t[k], *imu.f_m_s2[k], *imu.w_rad_s[k])
        lines.append((",".join(repr(float(x)) for x in v) + "\n").encode())
    return lines


def _ubx_frames(path: Path) -> list[bytes]:
    """The receiver's stream cut at its frames (NMEA among them), each as sent."""
    data = path.read_bytes()
    cuts = [m.start() for m in re.finditer(rb"\xb5\x62", data)]
    return [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True) if b > a]


def test_live_streams_over_tcp_and_a_pty_equal_the_run(walk, tmp_path):
    """The walk's IMU as CSV lines on a pseudo-terminal (serial://) and its receiver's own
    UBX stream (NAV-PVT among RAWX, SFRBX and NMEA) over TCP, with garbage bytes and lines
    injected and the GNSS connection dropped once mid-stream: with ``--sync`` the live
    solution equals ``pfnav run --live-start`` on the same samples written as files, every
    injected fault is counted, the reconnection too; the GGA, RMC and GST sentences its
    NMEA server sent read back (pynmea2) to the solution's position and σ."""
    cfg_imu = load_config(walk["cfg"]).imu
    imu, _ = read_imu_log(walk["imu"], cfg_imu)
    lines = _imu_lines(imu)
    (tmp_path / "imu.csv").write_bytes(b"".join(lines))
    cfg = tmp_path / "stream.toml"
    cfg.write_text(
        '[imu]\nformat = "generic-csv"\n[strapdown]\nlever_arm_frd_m = [0.0, 0.0, 0.0]\n'
    )
    # faults: a garbage line every 2000 samples, bytes between frames every 500 frames
    imu_chunks = []
    for k, ln in enumerate(lines):
        imu_chunks.append(ln)
        if k % 2000 == 1999:
            imu_chunks.append(b"#%&garbage, not a sample\n")
    frames = _ubx_frames(walk["ubx"])
    gnss_chunks = []
    for k, fr in enumerate(frames):
        gnss_chunks.append(fr)
        if k % 500 == 499:
            gnss_chunks.append(bytes(range(1, 120)))  # no 0xb5, no '$': pure damage
    n_garbage_lines = len(imu_chunks) - len(lines)
    n_garbage_bytes = 119 * (len(gnss_chunks) - len(frames))
    go = threading.Event()
    gnss = _Feeder(gnss_chunks, go, drop_after=len(gnss_chunks) // 2)
    gnss.start()
    master, slave = pty.openpty()
    os.set_blocking(master, True)
    proc = subprocess.Popen(
        [*PY, "live", "--config", cfg, "--imu", f"serial://{os.ttyname(slave)}?baud=115200",
         "--gnss", f"tcp://127.0.0.1:{gnss.port}", "--sync", "--start-window", WINDOW,
         "--nmea-out", "tcp://127.0.0.1:0", "--reconnect-s", "2", "--out", tmp_path / "live",
         "--no-figures"],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    port = None
    for line in proc.stderr:  # the server's port, once it listens
        m = re.search(r"serving NMEA on tcp://127\.0\.0\.1:(\d+)", line)
        if m:
            port = int(m.group(1))
            break
    assert port is not None
    client = socket.create_connection(("127.0.0.1", port))
    got = []
    reader = threading.Thread(target=lambda: got.append(_read_all(client)), daemon=True)
    reader.start()
    ready = {"client": False, "imu": False}
    for line in proc.stderr:  # the server has the client (from here it gets every epoch)
        ready["client"] |= "NMEA client" in line and "connected" in line
        # and the port is open (a serial port drops what came before it was opened)
        ready["imu"] |= "the imu stream" in line and "connected" in line
        if all(ready.values()):
            break
    go.set()
    for ch in imu_chunks:
        os.write(master, ch)
    time.sleep(0.5)
    os.close(master)  # the IMU's end: the port goes away
    err = proc.stderr.read()
    assert proc.wait(120) == 0, err
    reader.join(10)
    client.close()
    run = _run("run", "--config", cfg, "--imu", tmp_path / "imu.csv", "--gnss", walk["ubx"],
              "--gnss-format", "ubx", "--model", "strapdown", "--live-start", WINDOW,
              "--out", tmp_path / "run", "--no-figures")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert _same(tmp_path / "live" / "solution.csv", tmp_path / "run" / "solution.csv")
    s = json.loads((tmp_path / "live" / "summary.json").read_text())["live"]
    assert s["streams"]["imu"]["skipped"] == {"header": 1, "garbled_line": n_garbage_lines}
    gs = s["streams"]["gnss"]
    assert gs["skipped"]["garbled_bytes"] == n_garbage_bytes
    assert gs["skipped"]["nmea_sentences"] == 2010  # GGA, RMC, GLL 536 each, TXT 402
    assert gs["reconnects"] == 1 and gnss.connections == 2
    # the NMEA read back: each GGA's position and each GST's σ, the solution's at its time
    head, sol = _rows(tmp_path / "live" / "solution.csv")
    col = {h: i for i, h in enumerate(head)}
    text = got[0].decode("ascii")
    gga = [pynmea2.parse(x) for x in text.split("\r\n") if x.startswith("$GNGGA")]
    gst = [pynmea2.parse(x) for x in text.split("\r\n") if x.startswith("$GNGST")]
    assert len(gga) == sol.shape[0] == len(gst)  # every output, the start's too
    lat = np.array([g.latitude for g in gga])
    lon = np.array([g.longitude for g in gga])
    assert np.abs(lat - sol[:, col["lat"]]).max() < 1e-8
    assert np.abs(lon - sol[:, col["lon"]]).max() < 1e-8
    sd_n = np.array([float(g.std_dev_latitude) for g in gst])
    np.testing.assert_allclose(sd_n, sol[:, col["n_std"]], atol=6e-4)


def _read_all(sock: socket.socket) -> bytes:
    buf = bytearray()
    sock.settimeout(60)
    while True:
        try:
            b = sock.recv(65536)
        except (TimeoutError, OSError):
            break
        if not b:
            break
        buf += b
    return bytes(buf)


class _Paced(threading.Thread):
    """Sends (data time [s], bytes) at ``pace`` × real time from the data's ``t0`` once a
    client connects; those inside ``silent`` (a data-time window) are never sent."""

    def __init__(self, items, t0: float, pace: float, silent=(np.inf, np.inf)):
        super().__init__(daemon=True)
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.items, self.t0, self.pace, self.silent = items, t0, pace, silent

    def run(self) -> None:
        conn, _ = self.srv.accept()
        start = time.perf_counter()
        try:
            with conn:
                for t, b in self.items:
                    wait = start + (t - self.t0) / self.pace - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                    if not self.silent[0] <= t < self.silent[1]:
                        conn.sendall(b)
        except OSError:
            pass  # pfnav stopped first
        self.srv.close()


def test_live_says_a_silent_receiver_coasts_and_writes_its_files_on_ctrl_c(walk, tmp_path):
    """The walk at 10x real time over TCP, its receiver silent from 50 s to 95 s (no fix
    sent): stderr says the GNSS is silent and that the filter coasts, then that it is
    back; the outputs in between are marked coasting (JSON, GGA quality 6); Ctrl-C once the
    outputs pass 105 s writes the run's files, the summary saying it was interrupted."""
    from pfnav.io.ubx import pvt_frames, read_ubx

    imu, _ = read_imu_log(walk["imu"], load_config(walk["cfg"]).imu)
    t0 = float(imu.t[0])
    lines = _imu_lines(imu)[1:]
    fx = read_ubx(walk["ubx"])
    imu_feed = _Paced([(float(t), ln) for t, ln in zip(imu.t, lines, strict=True)], t0, 10.0)
    silent = (t0 + 50.0, t0 + 95.0)  # 4.5 s of wall time at 10x
    gnss_feed = _Paced(list(zip(fx.t.tolist(), pvt_frames(fx), strict=True)), t0, 10.0, silent)
    imu_feed.start()
    gnss_feed.start()
    cfg = tmp_path / "stream.toml"
    cfg.write_text(
        '[imu]\nformat = "generic-csv"\n[strapdown]\nlever_arm_frd_m = [0.0, 0.0, 0.0]\n'
    )
    proc = subprocess.Popen(
        [*PY, "live", "--config", cfg, "--imu", f"tcp://127.0.0.1:{imu_feed.port}",
         "--gnss", f"tcp://127.0.0.1:{gnss_feed.port}", "--start-window", WINDOW, "--json",
         "--out", tmp_path / "live", "--no-figures"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    got: dict = {"out": []}
    far = threading.Event()

    def read_out() -> None:  # stdout as it comes (a full pipe would hold the run up)
        for line in proc.stdout:
            got["out"].append(line)
            if json.loads(line)["t_gpst"] > t0 + 105.0:
                far.set()

    t_out = threading.Thread(target=read_out, daemon=True)
    t_err = threading.Thread(target=lambda: got.update(err=proc.stderr.read()), daemon=True)
    t_out.start()
    t_err.start()
    assert far.wait(90)  # the outputs have passed 105 s of the walk's 134
    proc.send_signal(2)  # SIGINT: Ctrl-C
    proc.wait(60)
    t_out.join(10)
    t_err.join(10)
    out, err = "".join(got["out"]), got["err"]
    assert proc.returncode == 0, err
    said = [ln for ln in err.splitlines() if ln.startswith("pfnav live:")]
    i_silent = next(i for i, s in enumerate(said) if "GNSS is silent" in s and "coasts" in s)
    i_back = next(i for i, s in enumerate(said) if "GNSS is back" in s)
    assert i_silent < i_back
    assert any("stopped (Ctrl-C)" in s for s in said)
    rows = [json.loads(x) for x in out.splitlines()]
    t = np.array([r["t_gpst"] for r in rows])
    coast = np.array([r["coasting"] for r in rows])
    inside = (t > silent[0] + 3.0) & (t < silent[1])
    outside = ((t > t0 + 31.0) & (t < silent[0])) | (t > silent[1] + 1.0)
    assert inside.sum() > 500 and coast[inside].all()
    # outside the silence it does not coast: at 10x real time a fix that reaches the run
    # 100 ms late (a busy machine: 2 of 10 runs beside the suite's other worker) is 1 s of
    # the walk without one, and marked so, rightly; a flag stuck on would mark most
    assert coast[outside].mean() < 0.02, np.flatnonzero(coast & outside)
    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert s["live"]["interrupted"] is True
    assert 105.0 < t[-1] - t0 < 133.0  # stopped before the walk's end (134 s)
    assert (tmp_path / "live" / "solution.csv").exists()


def test_an_nmea_stream_is_the_nmea_files_run(walk, tmp_path):
    """The walk receiver's NMEA sentences alone (GGA, RMC, GLL, TXT: what it sent beside
    its UBX) over TCP, cut at random places, with ``[gnss] format = "nmea"``: the live
    solution equals ``run --live-start`` on those sentences written as a file (the file
    reader and the stream join the same epochs: RMC before GGA, a speed without a course)."""
    data = walk["ubx"].read_bytes()
    nmea = b"".join(re.findall(rb"\$[A-Z]{5}[^$\r\n]{0,90}\*[0-9A-F]{2}\r?\n", data))
    (tmp_path / "gnss.nmea").write_bytes(nmea)
    imu, _ = read_imu_log(walk["imu"], load_config(walk["cfg"]).imu)
    lines = _imu_lines(imu)
    (tmp_path / "imu.csv").write_bytes(b"".join(lines))
    cfg = tmp_path / "stream.toml"
    cfg.write_text(
        '[imu]\nformat = "generic-csv"\n[gnss]\nformat = "nmea"\n'
        "[strapdown]\nlever_arm_frd_m = [0.0, 0.0, 0.0]\n"
    )
    rng = np.random.default_rng(5)
    cuts = np.sort(rng.choice(len(nmea), 400, replace=False))
    go = threading.Event()
    gnss = _Feeder([nmea[a:b] for a, b in zip([0, *cuts], [*cuts, len(nmea)], strict=True)], go)
    imu_feed = _Feeder(lines, go)
    gnss.start()
    imu_feed.start()
    go.set()
    lv = _pfnav("live", "--config", cfg, "--imu", f"tcp://127.0.0.1:{imu_feed.port}",
                "--gnss", f"tcp://127.0.0.1:{gnss.port}", "--sync", "--start-window", WINDOW,
                "--reconnect-s", "1", "--out", tmp_path / "live", "--no-figures")  # fmt: skip
    assert lv.returncode == 0, lv.stderr
    run = _run("run", "--config", cfg, "--imu", tmp_path / "imu.csv", "--gnss",
              tmp_path / "gnss.nmea", "--model", "strapdown", "--live-start", WINDOW,
              "--out", tmp_path / "run", "--no-figures")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert _same(tmp_path / "live" / "solution.csv", tmp_path / "run" / "solution.csv")
    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert s["samples"]["gnss"]["used"] > 500


@pytest.fixture(scope="module")
def drive_200hz(tmp_path_factory) -> Path:
    """A simulated 60 s drive, its IMU at 200 Hz and its fixes at 5 Hz (seed 4): its folder,
    simulated once for the module (each test takes a copy: :func:`_drive_200hz`)."""
    tmp = tmp_path_factory.mktemp("drive200")
    (tmp / "sim.toml").write_text(
        "[simulation3d]\nimu_rate_hz = 200.0\ngnss_rate_hz = 5.0\nduration_s = 60.0\n"
    )
    r = _run("simulate", "--model", "strapdown", "--config", tmp / "sim.toml",
             "--seed", 4, "--out", tmp / "sim")  # fmt: skip
    assert r.returncode == 0, r.stderr
    return tmp / "sim"


def _drive_200hz(drive: Path, tmp_path: Path) -> Path:
    """The test's own copy of the simulated drive's folder (it writes its files there)."""
    return Path(shutil.copytree(drive, tmp_path / "sim"))


def test_a_simulated_200_hz_drive_over_tcp_is_the_runs(drive_200hz, tmp_path):
    """A simulated drive's 200 Hz IMU lines and its fixes as a u-blox sends them (NAV-PVT
    frames, pfnav.io.ubx.pvt_frames) over two local TCP ports, with ``--sync``: the live
    solution equals ``run --live-start`` on the same files, and scores as the run does."""
    from pfnav.io.fixes import read_fixes
    from pfnav.io.ubx import pvt_frames

    sim = _drive_200hz(drive_200hz, tmp_path)
    frames = pvt_frames(read_fixes(sim / "gnss.pos", "auto"))
    (sim / "gnss.ubx").write_bytes(b"".join(frames))
    lines = (sim / "imu.csv").read_bytes().splitlines(keepends=True)
    go = threading.Event()
    imu_feed, gnss_feed = _Feeder(lines, go), _Feeder(frames, go)
    imu_feed.start()
    gnss_feed.start()
    go.set()
    common = ["--config", sim / "config.toml", "--truth", sim / "truth.pos", "--no-figures"]
    lv = _pfnav("live", *common, "--imu", f"tcp://127.0.0.1:{imu_feed.port}",
                "--gnss", f"tcp://127.0.0.1:{gnss_feed.port}", "--sync", "--start-window", 20,
                "--reconnect-s", "1", "--out", tmp_path / "live")  # fmt: skip
    assert lv.returncode == 0, lv.stderr
    run = _run("run", *common, "--imu", sim / "imu.csv", "--gnss", sim / "gnss.ubx",
              "--live-start", 20, "--out", tmp_path / "run")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert _same(tmp_path / "live" / "solution.csv", tmp_path / "run" / "solution.csv")
    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert s["samples"]["imu"]["used"] == len(lines) - 1  # every sample, none repeated
    assert s["rmse_position_m"] < s["rmse_gnss_only_m"]
    # one 60 s draw of the receiver's slow (Gauss-Markov) error is nearly one offset: inside
    # its 95 % region all the way or not; what one log can show is that it is not
    # over-confident (the plain run covers 1.000 here too)
    assert s["coverage_95_position"] >= 0.90


def _esf_stream(imu, fixes, frames_pvt, tag0: int = 2**32 - 9000, ppm: float = 20.0) -> bytes:
    """The drive as a u-blox receiver with its own IMU sends it: the samples as ESF-RAW
    messages of ten (their sensor tags counting ms of a clock ``ppm`` fast, wrapping 9 s in),
    each sent 20 ms after its newest sample, among the NAV-PVT frames sent 40 ms after their
    epochs; the values in ESF's units (2^-12 deg/s, 2^-10 m/s^2)."""
    from test_ubx_esf import esf_raw

    tags = np.round(tag0 + (imu.t - imu.t[0]) / (1e-3 * (1 + ppm * 1e-6))).astype(np.int64)
    gyro = np.round(np.rad2deg(imu.w_rad_s) * 2**12).astype(np.int64)
    acc = np.round(imu.f_m_s2 * 2**10).astype(np.int64)
    events = [(float(t) + 0.04, fr) for t, fr in zip(fixes.t, frames_pvt, strict=True)]
    for m in range(0, len(imu) - 9, 10):
        blocks = [
            (int(tags[j]), [(14, gyro[j, 0]), (13, gyro[j, 1]), (5, gyro[j, 2]),
                            (16, acc[j, 0]), (17, acc[j, 1]), (18, acc[j, 2])])
            for j in range(m, m + 10)
        ]  # fmt: skip
        events.append((float(imu.t[m + 9]) + 0.02, esf_raw(blocks)))
    events.sort(key=lambda e: e[0])
    return [b for _, b in events]


def test_the_receivers_own_imu_in_its_ubx_stream_is_the_runs(drive_200hz, tmp_path):
    """A simulated 200 Hz drive as one receiver's UBX stream over one TCP port (its IMU as
    ESF-RAW, its fixes as NAV-PVT; --imu and --gnss name the same port): the live solution
    equals ``run --live-start`` on the same stream written as a file (the sensor tags put
    on GPST from the first 20 s of epochs in both), and the early time base is good enough
    to fuse: better than the fixes, inside its 95 % region."""
    from pfnav.io.fixes import read_fixes
    from pfnav.io.ubx import pvt_frames

    sim = _drive_200hz(drive_200hz, tmp_path)
    fixes = read_fixes(sim / "gnss.pos", "auto")
    imu, _ = read_imu_log(sim / "imu.csv", load_config(sim / "config.toml").imu)
    frames = _esf_stream(imu, fixes, pvt_frames(fixes))
    (sim / "f9r.ubx").write_bytes(b"".join(frames))
    go = threading.Event()
    feed = _Feeder(frames, go)
    feed.start()
    go.set()
    common = ["--config", sim / "config.toml", "--truth", sim / "truth.pos", "--no-figures"]
    url = f"tcp://127.0.0.1:{feed.port}"
    lv = _pfnav("live", *common, "--imu", url, "--gnss", url, "--start-window", 20,
                "--reconnect-s", "1", "--out", tmp_path / "live")  # fmt: skip
    assert lv.returncode == 0, lv.stderr
    assert feed.connections == 1  # one connection carries both
    run = _run("run", *common, "--imu", sim / "f9r.ubx", "--gnss", sim / "f9r.ubx",
              "--live-start", 20, "--out", tmp_path / "run")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert _same(tmp_path / "live" / "solution.csv", tmp_path / "run" / "solution.csv")
    s = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert s["samples"]["imu"]["used"] == len(imu) // 10 * 10  # whole messages of ten
    assert s["live"]["streams"]["imu+gnss"]["skipped"] == {}
    tb = s["imu_time_base"]
    assert tb["imu_messages"] == "ESF-RAW" and tb["time_base_window_s"] == 20
    # the 20 ppm the tags run fast: inside the rates 20 s of messages' order allows
    lo, hi = tb["clock_rates_consistent_ppm"]
    assert lo < 20.0 < hi and tb["order_bound_s"] < 0.026  # half the 50 ms message spacing
    assert s["rmse_position_m"] < s["rmse_gnss_only_m"]
    assert s["coverage_95_position"] >= 0.90
    # against the same drive's samples on their true GPST (its CSV lines): the tags' early
    # time base costs at most centimetres (measured: 2.471 m against 2.476 m)
    csv_run = _run("run", *common, "--imu", sim / "imu.csv", "--gnss", sim / "gnss.pos",
                  "--live-start", 20, "--out", tmp_path / "csv")  # fmt: skip
    assert csv_run.returncode == 0, csv_run.stderr
    s_csv = json.loads((tmp_path / "csv" / "summary.json").read_text())
    assert abs(s["rmse_position_m"] - s_csv["rmse_position_m"]) < 0.05


def test_a_silence_before_the_start_begins_the_stream_again_and_one_after_is_said(walk):
    """The IMU silent for 2 s at 8 s (beyond [imu] max_gap_s = 1 s) and again at 90 s: the
    start is made from the samples after the first gap (those before skipped and counted,
    as a log cut there), the second is counted and bridged."""
    cfg = load_config(walk["cfg"])
    req = RunRequest(walk["imu"], walk["pos"], None, "strapdown", None, live_start=30.0)
    imu, ti, fx = causal.read_records(cfg, req)
    t0 = imu.t[0]
    keep = ~(((imu.t > t0 + 8.0) & (imu.t < t0 + 10.0)) | ((imu.t > t0 + 90) & (imu.t < t0 + 92)))
    run = causal.new_run(cfg, req, imu, ti)
    _feed(run, imu.select(keep), fx, 500)
    assert run.imu_skipped["before_a_gap"] == int((imu.t[keep] <= t0 + 8.0).sum())
    assert run.imu_t.view[0] >= t0 + 10.0
    assert len(run.imu_gaps) == 1 and 1.9 < run.imu_gaps[0] < 2.1
    assert run.s.t[run.s.k0] + run.t0 > t0 + 10.0  # started after the gap


@pytest.fixture(scope="module")
def car_live_start(tmp_path_factory):
    """drive0708 through ``run --live-start 60`` (what ``pfnav live`` does by default)."""
    drive = require_data("drive0708/imu_1934.csv").parent
    out = tmp_path_factory.mktemp("car-live")
    r = _run("run", "--config", ROOT / "examples" / "drive0708.toml",
            "--imu", drive / "imu_1934.csv", "--gnss", drive / "gnss_1934_sf.pos",
            "--truth", drive / "gnss_1934_sf.pos", "--outage", "60:15", "--live-start", 60,
            "--out", out, "--no-figures", "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads((out / "summary.json").read_text())


def test_the_default_live_start_on_the_car_covers(car_live_start):
    """The start, made at 75 s from a car mostly standing, takes the mount's yaw 6° off with
    a σ of 2.9°; the sideways constraint carries that doubt (speed × σ), so the 95 % region
    covers 0.91 (0.83 when the mount was taken as known), though the position is worse
    than the whole log's run (1.45 against 0.50 m: the price of deciding early)."""
    assert car_live_start["coverage_95_position"] >= 0.90


@pytest.mark.xfail(
    strict=True,
    reason="known defect, #25: the car's live start covers 0.91 "
    "(its interval 0.84-0.95): the mount and noise decided from a standing car",
)
def test_the_default_live_start_on_the_car_covers_95_percent(car_live_start):
    """The honest bar: the interval of the coverage (``coverage_95_position_interval``)
    holds 0.95 well inside it. Measured 0.911, interval 0.84–0.95: the start's mount yaw
    (6° off) and noise densities from a car that has hardly moved, frozen after the start."""
    iv = car_live_start["coverage_95_position_interval"]
    assert iv["high"] > 0.96 and car_live_start["coverage_95_position"] >= 0.93
