"""The RTKLIB .pos reader's two paths (:mod:`pfnav.io.rtklib`): numpy's C reader for a
file whose every epoch line is whole and the line-by-line reader for anything else give
the same fixes — values, line numbers, counts — or the same refusal."""

from __future__ import annotations

import numpy as np
import pytest

from pfnav.io import rtklib
from pfnav.io.tables import InputError
from pfnav.io.writers import write_rtklib_pos


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A .pos file of 30 epochs with velocities, as pfnav writes it: its lines."""
    p = tmp_path_factory.mktemp("pos") / "base.pos"
    n = 30
    rng = np.random.default_rng(1)
    t = 1.4357e9 + np.arange(n) * 0.1
    write_rtklib_pos(p, t, 40.0 + rng.normal(0, 1e-5, n), -105.0 + rng.normal(0, 1e-5, n),
                     1600.0 + rng.normal(0, 1, n), np.abs(rng.normal(0.3, 0.1, (n, 3))),
                     vel_enu_mps=rng.normal(0, 3, (n, 3)),
                     vel_std_enu_mps=np.abs(rng.normal(0.05, 0.01, (n, 3))))  # fmt: skip
    return p.read_text().splitlines()


def _edit(lines: list[str], k: int, f) -> list[str]:
    """``lines`` with its ``k``-th epoch line (after the header) replaced by ``f(line)``."""
    out = list(lines)
    out[3 + k] = f(out[3 + k])
    return out


VARIANTS = {
    "as written": lambda L: L,
    "a truncated line": lambda L: _edit(L, 5, lambda s: s[:40]),
    "a nan": lambda L: _edit(L, 7, lambda s: s.replace(s.split()[2], "nan", 1)),
    "a hash": lambda L: _edit(L, 3, lambda s: s.replace(s.split()[4], "#", 1)),
    "an underscore": lambda L: _edit(L, 3, lambda s: s.replace(s.split()[4], "1_6", 1)),
    "a bad date": lambda L: _edit(L, 2, lambda s: "2015-08-25" + s[10:]),
    "extra fields": lambda L: [s + " 9 9" if not s.startswith("%") else s for s in L],
    "blank and comment lines": lambda L: L[:10] + ["", "% a note"] + L[10:],
    "week and time of week": lambda L: (
        L[:3]
        + [f"1858 {100000 + 0.1 * i:.3f} " + " ".join(s.split()[2:]) for i, s in enumerate(L[3:])]
    ),  # fmt: skip
}


def _read(path, slow: bool, monkeypatch):
    with monkeypatch.context() as m:
        if slow:
            m.setattr(rtklib, "_epochs_at_once", lambda *a: None)
        try:
            return rtklib.read_rtklib_pos(path)
        except InputError as e:
            return str(e)


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_both_paths_read_a_pos_file_alike(name, base, tmp_path, monkeypatch):
    p = tmp_path / "v.pos"
    p.write_text("\n".join(VARIANTS[name](base)) + "\n")
    fast, slow = _read(p, False, monkeypatch), _read(p, True, monkeypatch)
    if isinstance(fast, str) or isinstance(slow, str):
        assert fast == slow
        return
    for k in ("t", "lat_deg", "lon_deg", "h_m", "quality", "n_sats", "std_enu_m",
              "vel_enu_mps", "vel_std_enu_mps", "lines"):  # fmt: skip
        np.testing.assert_array_equal(getattr(fast, k), getattr(slow, k), err_msg=k)
    assert (fast.rows_read, fast.skipped) == (slow.rows_read, slow.skipped)


def test_a_whole_file_takes_the_fast_path(base):
    assert rtklib._epochs_at_once(base, 3, 22, False) is not None
