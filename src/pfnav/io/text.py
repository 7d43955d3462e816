"""Text the readers share: a file's lines, decoded the one way every text reader takes
(UTF-8 or ASCII, a byte-order mark accepted, UTF-16 refused with one line), and numbers
read strictly (Python's ``float`` also takes ``1_000`` and Arabic-Indic digits, which no
log writes and a corrupted file may hold)."""

from __future__ import annotations

import re
from pathlib import Path


class InputError(ValueError):
    """Input that pfnav cannot use: one line naming the file, the line and the problem."""


def check_input_file(path: str | Path) -> Path:
    """``path`` as a file pfnav can read, checked before anything is opened: it exists, is
    a file (not a folder, not a link that leads nowhere or round in a loop) and is not
    empty.

    Raises
    ------
    InputError
        One line naming the file and what is wrong with it."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        if p.is_symlink():
            raise InputError(f"{p}: a symbolic link to nothing") from None
        raise InputError(f"{p}: no such file") from None
    except OSError as e:
        # ELOOP and the like: a link that never arrives anywhere
        raise InputError(f"{p}: cannot be opened: {e.strerror}") from None
    if p.is_dir():
        raise InputError(f"{p}: a folder, not a file")
    if st.st_size == 0 and p.is_file():
        raise InputError(f"{p}: the file is empty")
    return p


# a decimal number as logs write it: ASCII digits, a sign, a point, an exponent; or
# nan/inf (read, then skipped and counted as not finite)
NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(nan|inf|infinity)", re.I | re.A)


def strict_float(text: str) -> float:
    """``float(text)`` for a number as :data:`NUMBER` writes it; ValueError otherwise."""
    s = text.strip()
    if not NUMBER.fullmatch(s):
        raise ValueError(f"not a number: {text!r}")
    return float(s)


def read_text_lines(path: str | Path, binary_ok: bool = False) -> list[str]:
    """The lines of a text file (see the module notes). ``binary_ok``: a log that mixes
    text with binary frames (a receiver's NMEA among UBX), whose bytes that are not text
    are replaced, not refused."""
    p = check_input_file(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise InputError(f"{p}: cannot read: {e.strerror or e}") from None
    if data[:2] in (b"\xff\xfe", b"\xfe\xff") or (
        not binary_ok and data[:4096].count(b"\x00") > len(data[:4096]) // 10
    ):
        raise InputError(f"{p}: UTF-16 or binary, not text: pfnav reads UTF-8 (or ASCII) text")
    if data[:3] == b"\xef\xbb\xbf":
        data = data[3:]
    return data.decode("utf-8", errors="replace").splitlines()
