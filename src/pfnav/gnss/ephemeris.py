"""Broadcast ephemerides: decoded from a u-blox log's navigation messages, or read from a
RINEX navigation file — a cssrlib ``Nav`` either way, with what was found counted.

A u-blox receiver writes each navigation-message frame it demodulates as RXM-SFRBX: the
words as broadcast, 32 bits each, MSB first. :func:`decode_ubx_navigation` frames them as
cssrlib's decoders (``cssrlib.rawnav.RawNav``) expect and checks each frame first:

- **GPS LNAV** (L1 C/A, 10 words): each word's 30 bits sit below two padding bits, so the
  words packed big-endian are the subframe as cssrlib reads it; an ephemeris comes out once
  subframes 1–3 with one IODE are in. The words' parity is not checked here; the IODE of
  subframes 2 and 3 must match subframe 1's IODC (cssrlib's check), and the decoded
  satellite positions agree with RTKLIB's ``convbin`` decode of the same log to 0.2 mm
  (``tests/test_raw_gnss.py``).
- **GPS CNAV** (L2C and L5, 10 words, 300 bits): the frame's CRC-24Q over its first 276
  bits must equal its last 24; message type 30's Klobuchar terms are kept (``ion``), which
  LNAV carries only in subframe 4 page 18 (cssrlib does not decode that page).
- **Galileo I/NAV** (E1-B, 8 words): the even page part is the first 120 bits, the odd part
  the 120 after bit 128; their CRC-24Q (over 196 bits, the even part from its first bit and
  the odd part to the end of its data) must match before cssrlib sees the page.

A frame that fails its check is counted (``rejected``), never decoded. Each ephemeris also
records when the log first held it (``available_gpst``: a real-time filter may use it only
from then; walk0827's first GPS+Galileo fix in real time comes 26 s in).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfnav.io.tables import InputError

WEEK_S = 604800.0
KLOBUCHAR_ALPHA_SCALE = (2.0**-30, 2.0**-27, 2.0**-24, 2.0**-24)  # s, s/sc, s/sc², s/sc³
KLOBUCHAR_BETA_SCALE = (2.0**11, 2.0**14, 2.0**16, 2.0**16)  # s, s/sc, s/sc², s/sc³
CNAV_IONO_BIT = 192  # message type 30: 127 bits of header and clock, T_GD and four ISCs


@dataclass
class Ephemerides:
    """A cssrlib ``Nav`` (``nav.eph``: the ephemerides) with what was decoded: ``counts``
    per message kind (distinct satellite and issue of data), ``rejected`` frames per check,
    ``available_gpst`` per ephemeris (its index in ``nav.eph``: the GPST [s] the log first
    held it), ``ion`` the Klobuchar α and β (2, 4) or None, ``source``, and where Galileo's
    BGD(E1, E5b) is kept."""

    nav: object
    counts: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=dict)
    available_gpst: list = field(default_factory=list)
    ion: np.ndarray | None = None
    source: str = ""
    # where cssrlib keeps Galileo's BGD(E1, E5b) for I/NAV: tgd_b from the navigation
    # message (its RawNav), tgd from a RINEX file (its reader swaps the two)
    galileo_bgd_e1_e5b: str = "tgd_b"

    def satellites(self) -> list[str]:
        """The satellites with an ephemeris, as RINEX names them (``G10``), sorted."""
        from cssrlib.gnss import sat2id

        return sorted({sat2id(e.sat) for e in self.nav.eph})


def crc24q(data: bytes, nbits: int) -> int:
    """The CRC-24Q (polynomial 0x1864CFB, initial 0) of the first ``nbits`` bits of
    ``data``, MSB first: the check of GPS CNAV, Galileo I/NAV and RTCM 3 frames."""
    crc = 0
    for i in range(nbits):
        bit = (data[i >> 3] >> (7 - (i & 7))) & 1
        top = (crc >> 23) & 1
        crc = (crc << 1) & 0xFFFFFF
        if top ^ bit:
            crc ^= 0x864CFB
    return crc


def _bits(buf: bytes) -> np.ndarray:
    return np.unpackbits(np.frombuffer(buf, np.uint8))


def _value(bits: np.ndarray, pos: int, n: int, signed: bool = False) -> int:
    v = 0
    for b in bits[pos : pos + n]:
        v = (v << 1) | int(b)
    if signed and n and bits[pos]:
        v -= 1 << n
    return v


def _pack(bits: np.ndarray) -> bytes:
    return np.packbits(bits.astype(np.uint8)).tobytes()


def cnav_klobuchar(frame: bytes) -> np.ndarray | None:
    """The Klobuchar α and β (2, 4) of a GPS CNAV message type 30 (None for other types)."""
    bits = _bits(frame)
    if _value(bits, 14, 6) != 30:
        return None
    raw = [_value(bits, CNAV_IONO_BIT + 8 * k, 8, signed=True) for k in range(8)]
    alpha = [raw[k] * KLOBUCHAR_ALPHA_SCALE[k] for k in range(4)]
    beta = [raw[4 + k] * KLOBUCHAR_BETA_SCALE[k] for k in range(4)]
    return np.array([alpha, beta])


def inav_frame(words: list[int]) -> tuple[bytes, bool]:
    """A u-blox Galileo I/NAV frame (8 words) as cssrlib's decoder takes it (the even and
    the odd page part, 120 bits each, back to back) and whether its CRC-24Q holds."""
    bits = _bits(b"".join(struct.pack(">I", w) for w in words))
    even, odd = bits[:120], bits[128:248]
    crc_in = np.concatenate([np.zeros(4, np.uint8), even[:114], odd[:82]])
    ok = crc24q(_pack(crc_in), 200) == _value(odd, 82, 24)
    return _pack(np.concatenate([even, odd])), ok


class NavigationDecoder:
    """Decodes a u-blox log's RXM-SFRBX frames (``feed`` each message, then ``result``):
    the module notes say how each kind is checked. The week and time a decoder needs come
    from the log's RXM-RAWX epochs; frames before the first are passed over."""

    def __init__(self, source: str) -> None:
        from pfnav.gnss import require_cssrlib

        require_cssrlib()
        from cssrlib.gnss import Nav
        from cssrlib.rawnav import RawNav

        self.decoder = RawNav()
        self.nav = Nav()
        self.seen: set = set()
        self.counts = {"gps_lnav": 0, "gps_cnav": 0, "gal_inav": 0}
        self.rejected = {"cnav_crc": 0, "inav_crc": 0}
        self.available: list[float] = []
        self.ion = None
        self.week = self.tow = None
        self.source = source

    def feed(self, msg) -> None:
        from cssrlib.gnss import gpst2time, prn2sat, uGNSS

        ident = getattr(msg, "identity", "") if msg is not None else ""
        if ident == "RXM-RAWX":
            self.week, self.tow = msg.week, msg.rcvTow
            return
        if ident != "RXM-SFRBX" or self.week is None:
            return
        week, tow = self.week, self.tow
        words = [getattr(msg, f"dwrd_{i + 1:02d}") for i in range(msg.numWords)]
        g, s, sv = msg.gnssId, msg.sigId, msg.svId
        t = gpst2time(week, tow)
        eph, kind = None, None
        if g == 0 and s == 0 and len(words) == 10:
            kind = "gps_lnav"
            frame = b"".join(struct.pack(">I", w) for w in words)
            eph = self.decoder.decode_gps_lnav(week, t, prn2sat(uGNSS.GPS, sv), frame)
        elif g == 0 and s in (3, 4, 6, 7) and len(words) == 10:
            kind = "gps_cnav"
            frame = b"".join(struct.pack(">I", w) for w in words)
            if crc24q(frame, 276) != _value(_bits(frame), 276, 24):
                self.rejected["cnav_crc"] += 1
                return
            got = cnav_klobuchar(frame)
            if got is not None:
                self.ion = got
            eph = self.decoder.decode_gps_cnav(week, t, prn2sat(uGNSS.GPS, sv), frame)
        elif g == 2 and s in (0, 1) and len(words) == 8:  # E1-B (an M8 leaves sigId 0)
            kind = "gal_inav"
            frame, ok = inav_frame(words)
            if not ok:
                self.rejected["inav_crc"] += 1
                return
            eph = self.decoder.decode_gal_inav(week, t, prn2sat(uGNSS.GAL, sv), 0, frame)
        if eph is None:
            return
        key = (kind, eph.sat, eph.iode, eph.toes)
        if key in self.seen:
            return
        self.seen.add(key)
        self.counts[kind] += 1
        self.nav.eph.append(eph)
        self.available.append(week * WEEK_S + tow)

    def result(self) -> Ephemerides:
        if self.ion is not None:
            self.nav.ion = self.ion
        if not self.nav.eph:
            raise InputError(
                f"{self.source}: no broadcast ephemeris could be decoded from this log's "
                "navigation messages (RXM-SFRBX); give a RINEX navigation file with --nav"
            )
        return Ephemerides(
            self.nav, self.counts, self.rejected, self.available, self.ion, self.source
        )


def decode_ubx_navigation(path: str | Path) -> Ephemerides:
    """The broadcast ephemerides in a u-blox log's RXM-SFRBX frames (GPS LNAV and CNAV,
    Galileo I/NAV: :class:`NavigationDecoder`). :func:`pfnav.gnss.read_ubx_raw` reads the
    observations in the same pass."""
    from pfnav.io.ubx import _ubx_messages

    p = Path(path)
    dec = NavigationDecoder(str(p))
    for _, msg in _ubx_messages(p, _Skips()):
        dec.feed(msg)
    return dec.result()


class _Skips:
    """A skip counter for the framing of a log read only for its navigation messages."""

    def __init__(self) -> None:
        self.skipped: dict = {}
        self.first_skipped: dict = {}


def read_rinex_nav(path: str | Path) -> Ephemerides:
    """A RINEX navigation file's ephemerides (cssrlib's reader; GPS, Galileo, BeiDou, QZSS
    and the others it knows), with the Klobuchar terms of its header where given."""
    from pfnav.gnss import require_cssrlib

    require_cssrlib()
    from cssrlib.gnss import Nav, sat2id
    from cssrlib.rinex import rnxdec

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        nav = rnxdec().decode_nav(str(p), Nav())
    except (ValueError, IndexError) as e:
        raise InputError(f"{p}: not a RINEX navigation file cssrlib can read ({e})") from None
    if not isinstance(nav, Nav):  # its reader returns −1 below version 3.02
        raise InputError(f"{p}: not a RINEX 3.02 or later navigation file (cssrlib's reader)")
    if not nav.eph:
        raise InputError(f"{p}: no ephemerides in this navigation file")
    counts: dict = {}
    for e in nav.eph:
        counts[sat2id(e.sat)[0]] = counts.get(sat2id(e.sat)[0], 0) + 1
    # cssrlib's Nav starts with RTKLIB's default Klobuchar terms: only others are the file's
    ion = np.asarray(nav.ion, float)
    ion = None if (not np.any(ion) or np.array_equal(ion, Nav().ion)) else ion
    return Ephemerides(nav, counts, {}, [np.nan] * len(nav.eph), ion, str(p), "tgd")
