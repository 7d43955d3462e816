"""The size of ``report.html`` and how long it takes to write and to open, for the demo and
the real logs' default runs, in Debian's headless chromium (as tests/test_report.py drives it).

    python benchmarks/report.py [--data ../shared/data] [--out out/bench-report]

Prints, per run: the page's size (and plotly.js's share of it), the time ``pfnav report``
takes to write it, the browser's load time (navigation start to the load event: the figures
are drawn as the page is parsed, so they are all on screen by then) and the figures drawn."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def _pfnav(*args: str) -> None:
    r = subprocess.run([sys.executable, "-m", "pfnav.cli", *args], capture_output=True)
    if r.returncode != 0:
        sys.exit(f"pfnav {' '.join(args)} failed: {r.stderr.decode()[-400:]}")


def _load_time(driver, timeout_s: float = 30.0) -> float:
    """Seconds from navigation start to the end of the page's load event."""
    end = time.time() + timeout_s
    while time.time() < end:
        ms = driver.execute_script(
            "const n = performance.getEntriesByType('navigation')[0];"
            "return n && n.loadEventEnd > 0 ? n.loadEventEnd - n.startTime : null;"
        )
        if ms is not None:
            return ms / 1e3
        time.sleep(0.05)
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data",
        type=Path,
        default=Path(os.environ.get("PFNAV_DATA", ROOT.parent / "shared" / "data")),
    )
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench-report")
    a = ap.parse_args()
    import plotly.offline
    from test_report import _browser  # the test's own headless chromium

    drive, walk = a.data / "drive0708", a.data / "walk0827"
    windows = ["--outage", "60:20", "--outage", "90:20", "--outage", "230:20"]
    windows += ["--outage", "290:20", "--outage", "460:20"]
    runs = {
        "demo (1-D, simulated)": None,
        "drive0708 3-D EKF --smooth, 5 windows": [
            "run", "--config", str(ROOT / "examples" / "drive0708.toml"),
            "--imu", str(drive / "imu_1934.csv"), "--gnss", str(drive / "gnss_1934_sf.pos"),
            "--truth", str(drive / "gnss_1934_sf.pos"), *windows, "--smooth",
        ],
        "drive0708 1-D PF, 5 windows": [
            "run", "--config", str(ROOT / "examples" / "drive0708.toml"), "--model",
            "along-track", "--imu", str(drive / "imu_1934.csv"), "--gnss",
            str(drive / "gnss_1934_sf.pos"), "--truth", str(drive / "gnss_1934_sf.pos"), *windows,
        ],
        "walk0827 3-D EKF --smooth, 2 windows": [
            "run", "--config", str(ROOT / "examples" / "walk0827.toml"),
            "--imu", str(walk / "imu_1730.csv"), "--gnss", str(walk / "gnss_1730_sf.pos"),
            "--truth", str(walk / "gnss_1730_sf.pos"), "--outage", "25:15", "--outage", "55:15",
            "--smooth",
        ],
    }  # fmt: skip
    js = len(plotly.offline.get_plotlyjs().encode())
    print(f"plotly.js inside each page: {js / 1e6:.2f} MB")
    print(
        f"{'run':42s} {'size MB':>8s} {'write s':>8s} {'load s':>7s} {'figures':>8s} {'points':>8s}"
    )
    driver = _browser()
    try:
        for i, (name, args) in enumerate(runs.items()):
            out = a.out / f"run{i}"
            if args is None:
                _pfnav("demo", "--out", str(out))
            else:
                _pfnav(*args, "--out", str(out))
            tic = time.perf_counter()
            _pfnav("report", str(out))
            write_s = time.perf_counter() - tic
            page = out / "report.html"
            loads = []
            for _ in range(3):
                driver.get("about:blank")
                driver.get(page.resolve().as_uri())
                loads.append(_load_time(driver))
            figs = driver.execute_script(
                "return [...document.querySelectorAll('.js-plotly-plot')]"
                ".map(g => g._fullData.reduce((s, t) => s + (t.x ? t.x.length : 0), 0))"
            )
            print(
                f"{name:42s} {page.stat().st_size / 1e6:8.2f} {write_s:8.2f} "
                f"{min(loads):8.2f} {len(figs):8d} {sum(figs):8d}"
            )
    finally:
        driver.quit()


if __name__ == "__main__":
    main()
