"""The CSV reader's two paths (:mod:`pfnav.io.tables`): pyarrow's engine for a well-formed
file and the row-by-row reader for anything else give the same table — columns, line
numbers, counts — or the same one-line refusal, on files made to tell them apart."""

from __future__ import annotations

import numpy as np
import pytest

from pfnav.io import tables
from pfnav.io.tables import InputError, read_table

GOOD = "t,acc_x,note\n0,1.5,a\n0.01,-2,b\n0.02,3e-1,c\n"
CASES = {
    "plain": GOOD,
    "crlf": GOOD.replace("\n", "\r\n"),
    "no final newline": GOOD.rstrip("\n"),
    "spaces": "t , acc_x,note\n 0, 1.5 ,a\n0.01,-2,b\n",
    "nan and inf": "t,acc_x,note\n0,nan,a\n0.01,inf,b\n0.02,-Infinity,c\n0.03,+.5,d\n",
    "a blank line": "t,acc_x,note\n0,1,a\n\n0.01,2,b\n",
    "trailing blank lines": GOOD + "\n\n",
    "only commas": "t,acc_x,note\n0,1,a\n,,\n0.01,2,b\n",
    "quoted": 't,acc_x,note\n0,1,"a,b"\n0.01,2,c\n',
    "quoted header": '"t","acc_x",note\n0,1,a\n0.01,2,b\n',
    "duplicate column": "t,acc_x,acc_x\n0,1,2\n0.01,2,3\n",
    "short row": "t,acc_x,note\n0,1\n0.01,2,b\n",
    "long row": "t,acc_x,note\n0,1,a,x\n0.01,2,b\n",
    "not a number": "t,acc_x,note\n0,1,a\n0.01,x2,b\n",
    "nan(123)": "t,acc_x,note\n0,nan(123),a\n0.01,2,b\n",
    "underscore": "t,acc_x,note\n0,1_0,a\n0.01,2,b\n",
    "form feed in a text column": "t,acc_x,note\n0,1,a\x0cb\n0.01,2,b\n",
    "form feed in the header": "t,\x0cacc_x,note\n0,1,a\n0.01,2,b\n",
    "lone cr in the header": "t\r,acc_x,note\n0,1,a\n0.01,2,b\n",
    "double crlf": GOOD.replace("\n", "\r\r\n"),
    "tab": "t,acc_x,note\n0,\t1,a\n0.01,2,b\n",
    "header only": "t,acc_x,note\n",
    "missing column": "t,acc_y\n0,1\n",
    "time backwards": "t,acc_x,note\n0,1,a\n-1,2,b\n",
    "a NUL": "t,acc_x,note\n0,1,a\x00\n0.01,2,b\n",
}


def _result(path, slow: bool, monkeypatch):
    """The table (or the refusal's text) of ``path``, by the fast path where it takes the
    file, or by the row-by-row reader alone."""
    with monkeypatch.context() as m:
        if slow:
            m.setattr(tables, "_read_columnar", lambda *a: None)
        try:
            t = read_table(path, ("t", "acc_x"), optional=("gyro",))
        except InputError as e:
            return str(e)
    return t


@pytest.mark.parametrize("name", sorted(CASES))
def test_both_paths_read_a_file_alike(name, tmp_path, monkeypatch):
    p = tmp_path / "imu.csv"
    p.write_bytes(CASES[name].encode())
    fast, slow = _result(p, False, monkeypatch), _result(p, True, monkeypatch)
    if isinstance(slow, str) or isinstance(fast, str):
        assert fast == slow
        return
    assert list(fast.columns) == list(slow.columns)
    for k in fast.columns:
        np.testing.assert_array_equal(fast.columns[k], slow.columns[k])
    np.testing.assert_array_equal(fast.line_numbers, slow.line_numbers)
    assert (fast.rows_read, fast.skipped) == (slow.rows_read, slow.skipped)


def test_a_well_formed_file_takes_the_fast_path(tmp_path):
    """The fast path is not a dead branch: a plain file is read by it (and the suite's
    simulated logs with it)."""
    p = tmp_path / "imu.csv"
    p.write_text(GOOD)
    assert tables._read_columnar(p, ("t", "acc_x"), ()) is not None
