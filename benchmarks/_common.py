"""What the benchmark scripts share: running a pfnav command and timing it."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = [sys.executable, "-m", "pfnav.cli"]
DATA = os.environ.get("PFNAV_DATA", str(ROOT.parent / "shared/data"))


def sh(cmd: list, cwd: Path = ROOT, ok: tuple[int, ...] = (0,)) -> float:
    """Runs ``cmd`` (printed) in ``cwd``: its wall time [s]; an exit code outside ``ok``
    ends the benchmark with the command's last line of error."""
    print(shlex.join(map(str, cmd)), flush=True)
    tic = time.perf_counter()
    r = subprocess.run(list(map(str, cmd)), capture_output=True, text=True, cwd=cwd)
    if r.returncode not in ok:
        raise SystemExit(r.stderr.strip().splitlines()[-1])
    return time.perf_counter() - tic
