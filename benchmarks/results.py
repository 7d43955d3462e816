"""The documentation's results page (``docs/results.rst``), written from the benchmarks of the
commit it is run on (``make results``): every figure on the page is the printed output of a
command shown above it, run here, on this machine.

    python benchmarks/results.py [--out docs/results.rst] [--work out/results] [--quick]
                                 [--only NAME ...] [--allow-dirty]

The sections: the paper's scenario against the bound (``pfnav compare``), the outage drift
over seeds (``benchmarks/accuracy.py``), the shared real logs with the default filter of each
model and the 3-D bank (``benchmarks/trust_matrix.sh``), the raw measurements tightly coupled
against the loose fixes (``benchmarks/partial_outages.py``), the baselines a fusion must beat
(``benchmarks/extrapolation_1d.py``), and throughput (``benchmarks/bench_pf.py``,
``benchmarks/bench_ins.py``). ``--quick`` runs each with fewer seeds and runs, for checking
the script (the page says so at its top). A tree with changes not committed is refused
(the page names the commit), but for the page itself; ``--allow-dirty`` writes it anyway and
says so on it. About 25 minutes on 2 cores; the real logs come from ``PFNAV_DATA`` or
``../shared/data``."""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = os.environ.get("PFNAV_DATA", str(ROOT.parent / "shared" / "data"))


@dataclass
class Section:
    name: str
    title: str
    about: str  # what the figures are and how to read them (RST)
    cmd: list[str]
    quick: list[str] | None = None  # the same with fewer seeds or runs (None: the same)

    def command(self, quick: bool) -> list[str]:
        return self.quick if quick and self.quick is not None else self.cmd


def sections(work: Path) -> list[Section]:
    py = sys.executable
    bench = ROOT / "benchmarks"
    return [
        Section(
            "paper",
            "The paper's scenario and the bound",
            "Every filter over seeded drives of the paper's scenario (the simulated 150 s "
            "drive, a 20 s GNSS outage at 60 s), beside the posterior Cramér–Rao bound of the "
            "scenario's reference process (:doc:`maths`). ``÷ reference bound`` is each "
            "filter's RMSE over runs and time divided by the bound's RMS: on these pulse "
            "drives the bound is a yardstick, not a floor (it is a floor on its own process: "
            "``tests/test_bound.py``). ``coverage 95 %`` is the share of samples inside the "
            "filter's own 95 % interval.",
            [
                py,
                "-m",
                "pfnav.cli",
                "compare",
                "--scenario",
                "paper",
                "--runs",
                "100",
                "--particles",
                "100",
                "--particles",
                "1000",
                "--quiet",
                "--out",
                str(work / "paper"),
            ],
            [
                py,
                "-m",
                "pfnav.cli",
                "compare",
                "--scenario",
                "paper",
                "--runs",
                "8",
                "--particles",
                "100",
                "--quiet",
                "--out",
                str(work / "paper"),
            ],
        ),  # fmt: skip
        Section(
            "accuracy",
            "Outage drift over seeds",
            "The paper's figure of merit: the error at the end of the 20 s outage "
            "(``drift_m``), its median and worst over seeded drives, with the particle "
            "filter's 95 % coverage and RMSE, as ``pfnav run`` reports them.",
            [py, str(bench / "accuracy.py"), "--seeds", "40", "--particles", "100", "1000"],
            [py, str(bench / "accuracy.py"), "--seeds", "4", "--particles", "100"],
        ),  # fmt: skip
        Section(
            "real-logs",
            "The shared real logs",
            "drive0708 (a car) and walk0827 (a walk), their RTK fixes and the same fixes "
            "with a 2 m error added (``--gnss-degrade 2 --seed 1``: there the truth, the RTK "
            "track, is independent of the fixes fed), one 15 s outage 60 s after the first "
            "fix, with ``--smooth``: the default filter of each model and the 3-D bank. "
            "Coverage is forward / smoothed; ``at fixes`` is the fusion's RMSE at the fixes "
            "against the fixes' own. Where the truth is the RTK fixes fed, outside the window "
            "an honest σ covers its distance from those same fixes almost surely, so the "
            "whole run reads about 1 − share·0.05 (``honest``) and ``in`` (inside the window) "
            "is the coverage that says whether the σ is honest. The flags mark what misses "
            "the bars (forward coverage in [0.90, 0.99], smoothed in [0.85, 0.99], the fusion "
            "at the fixes better than the fixes).",
            ["bash", str(bench / "trust_matrix.sh"), str(work / "trust")],
            ["bash", str(bench / "trust_matrix.sh"), str(work / "trust"), "^drive-rtk-3d"],
        ),  # fmt: skip
        Section(
            "raw",
            "Raw measurements: loose against tight",
            "walk0827's own u-blox log, its satellites' pseudoranges and Dopplers: the loose "
            "fusion of the single-point fixes of the satellites left against the tight "
            "coupling, with all satellites removed (K = 0) or K kept during the data "
            "README's two 15 s windows; scored against the RTK track less its constant "
            "offset (the base station's datum).",
            [py, str(bench / "partial_outages.py")],
        ),  # fmt: skip
        Section(
            "baseline",
            "Baselines a fusion must beat",
            "drive0708's five 20 s windows bridged without any IMU: on at the last RTK speed "
            "before each window. An inertial fusion that drifts more than this has not used "
            "its IMU. (The fixes alone, the other baseline, are in every table above.) Peer "
            "implementations are not re-run here: none is a dependency of pfnav.",
            [py, str(bench / "extrapolation_1d.py")],
        ),  # fmt: skip
        Section(
            "throughput-1d",
            "Throughput: the particle filter",
            "Particle-steps per second and real-time factor of the compiled 1-D particle "
            "filter (one core, kernels compiled first), and its peak memory.",
            [py, str(bench / "bench_pf.py"), "--max-exp", "5", "--repeat", "2"],
            [py, str(bench / "bench_pf.py"), "--max-exp", "3", "--repeat", "1"],
        ),  # fmt: skip
        Section(
            "throughput-3d",
            "Throughput: the strapdown filters",
            "The 3-D EKF and the EKF bank at several sizes on a simulated 240 s drive at "
            "100 Hz (one core, kernels compiled first).",
            [py, str(bench / "bench_ins.py"), "--particles", "1", "50", "200", "--repeat", "1"],
            [py, str(bench / "bench_ins.py"), "--particles", "1", "--repeat", "1"],
        ),  # fmt: skip
    ]


def _git(*args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()


def _literal(text: str) -> str:
    lines = text.rstrip().splitlines() or ["(no output)"]
    return ".. code-block:: text\n\n" + "\n".join(f"   {ln}" if ln else "" for ln in lines)


def _run(sec: Section, quick: bool) -> tuple[str, float]:
    cmd = sec.command(quick)
    env = dict(os.environ, PFNAV_DATA=DATA)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    print(f"[{sec.name}] {shlex.join(cmd)}", flush=True)
    tic = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - tic
    if r.returncode != 0:
        tail = (r.stderr.strip() or r.stdout.strip()).splitlines()[-5:]
        raise SystemExit(f"[{sec.name}] failed ({r.returncode}): " + " | ".join(tail))
    return r.stdout, wall


def _shown(cmd: list[str]) -> str:
    """The command as a reader runs it from the checkout (paths relative, `python`)."""
    out = []
    for c in cmd:
        if c == sys.executable:
            c = "python"
        elif c.startswith(str(ROOT) + os.sep):
            c = os.path.relpath(c, ROOT)
        out.append(c)
    return shlex.join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results.rst")
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "results")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--allow-dirty", action="store_true")
    a = ap.parse_args()
    page = a.out.resolve()
    dirty = [
        ln for ln in _git("status", "--porcelain").splitlines()
        if ln[3:].strip() != os.path.relpath(page, ROOT)
    ]  # fmt: skip
    if dirty and not a.allow_dirty:
        raise SystemExit(
            f"{len(dirty)} file(s) changed and not committed ({dirty[0][3:]}, …): the page "
            "names the commit its figures come from (--allow-dirty to write it anyway)"
        )
    a.work.mkdir(parents=True, exist_ok=True)
    # a folder of this run's own: no figure on the page can come from an earlier run's files
    # (a run that fails leaves nothing for a table to read)
    work = Path(tempfile.mkdtemp(prefix="run-", dir=a.work))
    commit = _git("rev-parse", "--short=12", "HEAD")
    chosen = [s for s in sections(work) if a.only is None or s.name in a.only]
    parts = []
    total = 0.0
    for sec in chosen:
        text, wall = _run(sec, a.quick)
        total += wall
        parts.append(
            f"{sec.title}\n{'-' * len(sec.title)}\n\n{sec.about}\n\n"
            f"::\n\n   {_shown(sec.command(a.quick))}\n\n"
            f"{_literal(text)}\n\n*({wall:.0f} s)*\n"
        )
    head = "Results\n=======\n\n"
    head += (
        f"Written by ``make results`` (``benchmarks/results.py``) on commit ``{commit}``"
        + (" **with changes not committed**" if dirty else "")
        + f", {time.strftime('%Y-%m-%d')}, on {os.cpu_count()} cores ({platform.machine()}, "
        f"Python {platform.python_version()}), in {total / 60:.0f} minutes. Every figure "
        "below is the printed output of the command above it, run then; run it again to "
        "check it. How the figures moved from one change to the next is in the CHANGELOG.\n\n"
    )
    if a.only is not None:
        head += (
            f".. warning:: Written with ``--only {' '.join(a.only)}``: the other sections are "
            "not on this page. Run ``make results`` for the page.\n\n"
        )
    if a.quick:
        head += (
            ".. warning:: Written with ``--quick``: fewer seeds and runs than the figures "
            "pfnav claims rest on. Run ``make results`` for the page.\n\n"
        )
    page.write_text(head + "\n".join(parts))
    print(f"wrote {page} ({total:.0f} s)")


if __name__ == "__main__":
    main()
