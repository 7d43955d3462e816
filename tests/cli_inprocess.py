"""``pfnav`` run in the test's own process: typer's ``CliRunner`` on :data:`pfnav.cli.app`.

The one-line error path, the exit codes and the ``pfnav: warning:`` lines are all made inside
the app (``OneErrorPath.main`` in ``src/pfnav/cli.py``), so a run here exercises them as a
subprocess does, without its 1-3.5 s of Python start-up, imports and numba cache loading.
What only a real process shows (the installed console script, the interpreter's own exit
status, output written below Python) stays checked where a test still starts one
(``test_cli.py``: ``test_simulate_run_end_to_end`` and one bad-input case).

An in-process run shares the process: give it the environment variables a subprocess would
have had (``env``) and the folder it would have started in (``cwd``). CliRunner's output
streams are no terminal, as a subprocess's pipes were not: rich draws no progress bar and
keeps its default width (set ``COLUMNS`` through ``env`` where wrapped text is matched).
"""

from __future__ import annotations

import contextlib
import copy
import functools
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from typer.testing import CliRunner


@dataclass(frozen=True)
class Ran:
    """What ``subprocess.run(..., capture_output=True, text=True)`` gives, in-process."""

    returncode: int
    stdout: str
    stderr: str
    output: str  # stdout and stderr interleaved in the order written, as on a terminal


def pfnav_inprocess(
    *args: object,
    cwd: str | os.PathLike | None = None,
    env: Mapping[str, str | None] | None = None,
) -> Ran:
    """``pfnav ARGS...`` (each argument as ``str``) in this process, from the folder ``cwd``
    (back again after) with ``env`` over this process's environment. An exception the app
    does not turn into its one line (only under ``PFNAV_TRACEBACK``) is raised here."""
    from pfnav.cli import app

    where = contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext()
    with where:
        r = CliRunner().invoke(app, [str(a) for a in args], env=env, catch_exceptions=False)
    return Ran(r.exit_code, r.stdout, r.stderr, r.output)


def memo_by_file(fn):
    """``fn`` read once for the same arguments and the same file (its size and time): a deep
    copy of the first result on every call, so that no run sees another's changes."""
    done: dict = {}

    @functools.wraps(fn)
    def memo(path, *args, **kw):
        try:
            st = Path(path).stat()
        except OSError:  # the function's own error, not the memo's
            return fn(path, *args, **kw)
        key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns, args, tuple(kw.items()))
        if key not in done:
            done[key] = fn(path, *args, **kw)
        return copy.deepcopy(done[key])

    return memo
