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


def is_utf16(head: bytes) -> bool:
    """Whether the first bytes of a file are UTF-16 text: its byte-order mark, or ASCII
    characters every other byte (a NUL in most of one parity's bytes, almost none in the
    other's)."""
    if head[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return True
    even, odd = head[0::2], head[1::2]
    if len(odd) < 8:
        return False
    for a, b in ((even, odd), (odd, even)):
        if b.count(0) > 0.4 * len(b) and a.count(0) < 0.05 * len(a):
            return True
    return False


def refuse_utf16(path: str | Path) -> None:
    """One line for a UTF-16 file where a format is being told from the content, before a
    "cannot tell the format" that would name the wrong cause."""
    with open(path, "rb") as fh:
        head = fh.read(4096)
    if is_utf16(head):
        raise InputError(
            f"{path}: UTF-16 text: pfnav reads UTF-8 (or ASCII) text; save it as UTF-8"
        )


def read_text_lines(path: str | Path, binary_ok: bool = False) -> list[str]:
    """The lines of a text file (see the module notes). ``binary_ok``: a log that mixes
    text with binary frames (a receiver's NMEA among UBX), whose bytes that are not text
    are replaced, not refused."""
    p = check_input_file(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise InputError(f"{p}: cannot read: {e.strerror or e}") from None
    if is_utf16(data[:4096]) or (
        not binary_ok and data[:4096].count(b"\x00") > len(data[:4096]) // 10
    ):
        raise InputError(f"{p}: UTF-16 or binary, not text: pfnav reads UTF-8 (or ASCII) text")
    if data[:3] == b"\xef\xbb\xbf":
        data = data[3:]
    return data.decode("utf-8", errors="replace").splitlines()
