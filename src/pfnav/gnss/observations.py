"""Raw GNSS observations: per epoch, per satellite and signal, the pseudorange, the Doppler
and the C/N0 a receiver measured.

One row a measurement (:class:`RawObservations`), so that a filter selects by signal, system
or epoch with a mask and never loops over satellites in Python. Two sources:

- a u-blox log's RXM-RAWX (:func:`read_rawx`, framed by pyubx2): the receiver's time of week
  and week, each measurement's signal (u-blox's gnssId/sigId, written as RINEX 3's
  observation code: GPS L1 C/A is ``1C``, L2 CL ``2L``, Galileo E1 C ``1C``, E5a Q ``5Q`` …),
  its reported standard deviations (prStd 0.01·2ⁿ m, doStd 0.002·2ⁿ Hz) and its validity
  flags; a measurement the receiver marks invalid is kept with ``pr_valid`` false, so a
  caller counts what it drops;
- a RINEX 3 observation file (:func:`read_rinex_obs`, cssrlib's reader), for logs converted
  by RTKLIB's ``convbin`` or written by another receiver.

Times are GPST seconds since the GPS epoch (1980-01-06), the fixes' scale. The Doppler is in
Hz with RINEX's sign (positive while the satellite approaches), as u-blox reports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfnav.io.records import note_skip
from pfnav.io.tables import InputError

WEEK_S = 604800.0

# u-blox gnssId → RINEX system letter; (gnssId, sigId) → RINEX 3 observation code (band and
# attribute), from the u-blox F9/X20 interface descriptions' signal tables
UBX_SYSTEMS = {0: "G", 1: "S", 2: "E", 3: "C", 5: "J", 6: "R", 7: "I"}
UBX_SIGNALS = {
    (0, 0): "1C", (0, 3): "2L", (0, 4): "2S", (0, 6): "5I", (0, 7): "5Q",
    (1, 0): "1C",
    (2, 0): "1C", (2, 1): "1B", (2, 3): "5I", (2, 4): "5Q", (2, 5): "7I", (2, 6): "7Q",
    (2, 8): "6B", (2, 9): "6C", (2, 10): "6A",
    (3, 0): "2I", (3, 1): "2I", (3, 2): "7I", (3, 3): "7I", (3, 4): "6I", (3, 10): "6I",
    (3, 5): "1P", (3, 6): "1D", (3, 7): "5P", (3, 8): "5D",
    (5, 0): "1C", (5, 1): "1Z", (5, 4): "2S", (5, 5): "2L", (5, 8): "5I", (5, 9): "5Q",
    (6, 0): "1C", (6, 2): "2C",
    (7, 0): "5A",
}  # fmt: skip


@dataclass
class RawObservations:
    """Raw measurements, one row each; ``t_epoch`` (E,) the epochs' GPST [s], ``epoch`` (M,)
    each row's epoch index. Per row: ``system`` (RINEX letter), ``prn``, ``signal`` (RINEX
    3 code), ``pseudorange_m``, ``doppler_hz``, ``cno_dbhz``, ``pr_std_m`` and
    ``doppler_std_hz`` (NaN: not reported), ``lock_s`` (how long the carrier has been
    tracked; NaN: not reported), ``pr_valid``. ``skipped`` counts what could not be read."""

    t_epoch: np.ndarray
    epoch: np.ndarray
    system: np.ndarray
    prn: np.ndarray
    signal: np.ndarray
    pseudorange_m: np.ndarray
    doppler_hz: np.ndarray
    cno_dbhz: np.ndarray
    pr_std_m: np.ndarray
    doppler_std_hz: np.ndarray
    lock_s: np.ndarray
    pr_valid: np.ndarray
    source: str = ""
    skipped: dict = field(default_factory=dict)
    first_skipped: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.epoch.size)

    @property
    def satellite(self) -> np.ndarray:
        """Each row's satellite as RINEX writes it, ``G10``, ``E07``."""
        return np.char.add(self.system.astype("U1"), np.char.zfill(self.prn.astype("U3"), 2))

    def select(self, mask: np.ndarray) -> RawObservations:
        """The rows ``mask`` keeps (the epochs all stay)."""
        cols = {
            k: getattr(self, k)[mask]
            for k in (
                "epoch", "system", "prn", "signal", "pseudorange_m", "doppler_hz",
                "cno_dbhz", "pr_std_m", "doppler_std_hz", "lock_s", "pr_valid",
            )
        }  # fmt: skip
        return RawObservations(
            self.t_epoch, **cols, source=self.source, skipped=dict(self.skipped),
            first_skipped=dict(self.first_skipped),
        )  # fmt: skip


def _columns(rows: dict[str, list], t_epoch: list[float], source: str) -> RawObservations:
    return RawObservations(
        np.asarray(t_epoch, float),
        np.asarray(rows["epoch"], np.int64),
        np.asarray(rows["system"], "U1"),
        np.asarray(rows["prn"], np.int64),
        np.asarray(rows["signal"], "U2"),
        np.asarray(rows["pseudorange_m"], float),
        np.asarray(rows["doppler_hz"], float),
        np.asarray(rows["cno_dbhz"], float),
        np.asarray(rows["pr_std_m"], float),
        np.asarray(rows["doppler_std_hz"], float),
        np.asarray(rows["lock_s"], float),
        np.asarray(rows["pr_valid"], bool),
        source=source,
    )


ROW_KEYS = (
    "epoch", "system", "prn", "signal", "pseudorange_m", "doppler_hz", "cno_dbhz", "pr_std_m",
    "doppler_std_hz", "lock_s", "pr_valid",
)  # fmt: skip


class RawxCollector:
    """Collects RXM-RAWX messages into :class:`RawObservations` (``feed`` each message of a
    log, then ``result``); counts a signal it does not know under ``unknown_signal``."""

    def __init__(self, source: str) -> None:
        self.rows: dict[str, list] = {k: [] for k in ROW_KEYS}
        self.t_epoch: list[float] = []
        self.skips = _columns(self.rows, self.t_epoch, source)  # the counters meanwhile
        self.source = source

    def feed(self, n: int, msg) -> None:
        if msg is None or getattr(msg, "identity", "") != "RXM-RAWX":
            return
        rows = self.rows
        k = len(self.t_epoch)
        self.t_epoch.append(msg.week * WEEK_S + msg.rcvTow)
        for i in range(1, msg.numMeas + 1):
            g = getattr(msg, f"gnssId_{i:02d}")
            s = getattr(msg, f"sigId_{i:02d}")
            code = UBX_SIGNALS.get((g, s))
            if code is None:
                note_skip(self.skips, "unknown_signal", f"message {n}: gnssId {g} sigId {s}")
                continue
            rows["epoch"].append(k)
            rows["system"].append(UBX_SYSTEMS[g])
            rows["prn"].append(getattr(msg, f"svId_{i:02d}"))
            rows["signal"].append(code)
            rows["pseudorange_m"].append(getattr(msg, f"prMes_{i:02d}"))
            rows["doppler_hz"].append(getattr(msg, f"doMes_{i:02d}"))
            rows["cno_dbhz"].append(getattr(msg, f"cno_{i:02d}"))
            rows["pr_std_m"].append(0.01 * 2.0 ** getattr(msg, f"prStd_{i:02d}"))
            rows["doppler_std_hz"].append(0.002 * 2.0 ** getattr(msg, f"doStd_{i:02d}"))
            rows["lock_s"].append(1e-3 * getattr(msg, f"locktime_{i:02d}"))
            rows["pr_valid"].append(bool(getattr(msg, f"prValid_{i:02d}")))

    def result(self) -> RawObservations:
        if not self.t_epoch:
            raise InputError(f"{self.source}: no RXM-RAWX raw measurements in this u-blox log")
        obs = _columns(self.rows, self.t_epoch, self.source)
        obs.skipped, obs.first_skipped = self.skips.skipped, self.skips.first_skipped
        return obs


def read_rawx(path: str | Path) -> RawObservations:
    """The RXM-RAWX epochs of a u-blox log (any other message is passed over; a frame pyubx2
    cannot read is counted under ``unparsed_frame``, a measurement of a signal this reader
    does not know under ``unknown_signal``). No RXM-RAWX at all is one clear line.
    :func:`pfnav.gnss.read_ubx_raw` reads the ephemerides in the same pass."""
    from pfnav.io.ubx import _ubx_messages

    p = Path(path)
    got = RawxCollector(str(p))
    for n, msg in _ubx_messages(p, got.skips):
        got.feed(n, msg)
    return got.result()


def read_rinex_obs(path: str | Path) -> RawObservations:
    """A RINEX 3 observation file's code, Doppler and C/N0 (cssrlib's reader): every system
    its header lists, on the first code signal the header names for it (GPS ``C1C`` in
    RTKLIB's files; cssrlib's reader takes one count of signals for all systems). A
    pseudorange of 0 (not observed) is kept with ``pr_valid`` false; no standard deviations
    or lock times (NaN)."""
    from pfnav.gnss import require_cssrlib

    require_cssrlib()
    from cssrlib.gnss import sat2prn, sys2char, time2gpst, uTYP
    from cssrlib.rinex import rnxdec

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    dec = rnxdec()
    if dec.decode_obsh(str(p)) != 0 or not dec.sig_map:
        raise InputError(f"{p}: not a RINEX 3 observation file (cssrlib reads 3.02 and later)")
    # per system the first code signal its header names (cssrlib's reader takes the same
    # number of signals of a type in every system), with its Doppler (D) and C/N0 (S)
    signals = [s for sys_map in dec.sig_map.values() for s in sys_map.values()]
    codes = []
    for sys_map in dec.sig_map.values():
        first = [s for s in sys_map.values() if s.typ == uTYP.C][:1]
        codes += first
    wanted = list(codes)
    for typ in (uTYP.D, uTYP.S):
        # a Doppler or C/N0 only where every system has one (cssrlib's reader takes the
        # same count of each type in every system)
        twins = [c.toTyp(typ) for c in codes]
        if all(any(s == t for s in signals) for t in twins):
            wanted += twins
    dec.setSignals(wanted)
    rows: dict[str, list] = {k: [] for k in ROW_KEYS}
    t_epoch: list[float] = []
    try:
        while True:
            obs = dec.decode_obs()
            if obs.t.time == 0:
                break
            week, tow = time2gpst(obs.t)
            k = len(t_epoch)
            t_epoch.append(week * WEEK_S + tow)
            for j, sat in enumerate(obs.sat):
                sys_, prn = sat2prn(sat)
                tab = obs.sig[sys_]
                for m, sig in enumerate(tab[uTYP.C]):
                    pr = obs.P[j, m]
                    rows["epoch"].append(k)
                    rows["system"].append(sys2char(sys_))
                    rows["prn"].append(prn)
                    rows["signal"].append(sig.str()[1:3])
                    rows["pseudorange_m"].append(pr)
                    d = [i for i, s in enumerate(tab.get(uTYP.D, [])) if s == sig.toTyp(uTYP.D)]
                    c = [i for i, s in enumerate(tab.get(uTYP.S, [])) if s == sig.toTyp(uTYP.S)]
                    rows["doppler_hz"].append(obs.D[j, d[0]] if d else np.nan)
                    rows["cno_dbhz"].append(obs.S[j, c[0]] if c else np.nan)
                    rows["pr_std_m"].append(np.nan)
                    rows["doppler_std_hz"].append(np.nan)
                    rows["lock_s"].append(np.nan)
                    rows["pr_valid"].append(pr > 0.0)
    finally:
        dec.fobs.close()
    if not t_epoch:
        raise InputError(f"{p}: no observation epochs")
    return _columns(rows, t_epoch, str(p))
