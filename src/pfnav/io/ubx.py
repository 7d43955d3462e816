"""u-blox UBX logs: NAV-PVT fixes, and the receiver's own IMU (ESF-RAW or ESF-MEAS), parsed
with pyubx2.

A NAV-PVT epoch's time is its UTC date and time (with ``nano``) when the receiver marks both
valid, converted to GPST with leap seconds; the position is WGS-84 latitude, longitude and
ellipsoidal height; velocity north-east-down becomes east-north-up; hAcc/vAcc are the reported
standard deviations. Quality (RTKLIB's Q): carrier solution fixed → 1, float → 2, a 3-D fix
→ 5, anything without ``gnssFixOk`` → 0. Epochs without a valid time, and bytes pyubx2 cannot
frame, are skipped and counted; so are the epochs a damaged stream lost with them, found as
the gaps in the epochs' regular ``iTOW`` (``lost_epoch``).

The IMU (:func:`read_ubx_imu`): ESF-RAW when the log has any, else ESF-MEAS; data types 14, 13,
5 are the gyro x, y, z (deg/s · 2⁻¹², becoming rad/s), 16, 17, 18 the accelerometer x, y, z
(m/s² · 2⁻¹⁰), on the receiver's sensor axes; the gyro temperature (12) and any other type are
not read. The sensor time tags (ms of receiver local time) are put on GPST by the NAV-PVT
epochs of the same log (see :func:`read_ubx_imu_timed`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pyubx2 import ERR_LOG, UBX_PROTOCOL, UBXReader

from pfnav.io.gnsstime import datetime_to_gpst
from pfnav.io.records import GnssFixes, ImuSamples, note_skip
from pfnav.io.tables import InputError

if TYPE_CHECKING:
    from pfnav.config import ImuConfig

ESF_GYRO = {14: 0, 13: 1, 5: 2}  # ESF data type → axis x, y, z
ESF_ACC = {16: 0, 17: 1, 18: 2}
GYRO_LSB_DEG_S = 2.0**-12
ACC_LSB_M_S2 = 2.0**-10
NOMINAL_TICK_S = 1e-3  # the sensor time tag counts ms of receiver local time
TAG_RESET_TICKS = 1000  # a stream's tags this far behind the newest: the sensor's clock reset


def looks_like_ubx(path: Path) -> bool:
    """True when the file holds UBX sync characters near its start."""
    try:
        with open(path, "rb") as fh:
            return b"\xb5\x62" in fh.read(4096)
    except OSError:
        return False


def _pvt_stamp(msg) -> np.datetime64:
    """The UTC time of a NAV-PVT epoch, ns."""
    return np.datetime64(
        f"{msg.year:04d}-{msg.month:02d}-{msg.day:02d}T{msg.hour:02d}:{msg.min:02d}:"
        f"{msg.second:02d}",
        "ns",
    ) + np.timedelta64(int(msg.nano), "ns")


def _ubx_messages(p: Path, record) -> Iterator[tuple[int, object]]:
    """Every frame of a UBX log as ``(n, message)`` (``message`` None where pyubx2 framed it
    but could not parse it); a frame it cannot frame is counted on ``record`` (GnssFixes or
    ImuSamples) under ``unparsed_frame``. A missing file is one line."""
    try:
        stream = p.open("rb")
    except FileNotFoundError as e:
        raise InputError(f"{p}: no such file") from e
    n = 0

    def on_error(err) -> None:
        note_skip(record, "unparsed_frame", f"after message {n}: {err}")

    with stream:
        reader = UBXReader(
            stream, protfilter=UBX_PROTOCOL, quitonerror=ERR_LOG, errorhandler=on_error
        )
        while True:
            at = stream.tell()
            try:
                raw, msg = reader.read()
            except (UnicodeDecodeError, ValueError, IndexError) as err:
                # pyubx2 decodes a '$' among binary bytes as an NMEA sentence outside its
                # own error handling: the bytes it took are a frame it could not read
                on_error(err)
                if stream.tell() == at:
                    return
                continue
            if raw is None:
                return
            n += 1
            yield n, msg


def pvt_row(msg) -> tuple | str:
    """One NAV-PVT message as a fix's row (UTC stamp, lat [deg], lon [deg], h [m], quality,
    satellites, hAcc [m], vAcc [m], velocity E, N, U [m/s]), or why it is skipped (a reason
    of the skipped counts): the file's reader and a stream's take each message alike."""
    if not hasattr(msg, "carrSoln"):  # a frame shorter than a NAV-PVT's 92 bytes
        return "short_frame"
    if not (msg.validDate and msg.validTime):
        return "no_valid_time"
    if not msg.gnssFixOk:
        q = 0
    elif msg.carrSoln == 2:
        q = 1
    elif msg.carrSoln == 1:
        q = 2
    else:
        q = 5
    try:
        stamp = _pvt_stamp(msg)
    except ValueError:  # a date that is no date (a frame corrupted inside its checksum)
        return "bad_time"
    return (
        stamp,
        msg.lat,
        msg.lon,
        msg.height / 1000.0,
        q,
        msg.numSV,
        msg.hAcc / 1000.0,
        msg.vAcc / 1000.0,
        msg.velE / 1000.0,
        msg.velN / 1000.0,
        -msg.velD / 1000.0,
    )


def pvt_fixes(rows: list[tuple], fixes: GnssFixes) -> GnssFixes:
    """``fixes`` (its counts and source) filled with the rows of :func:`pvt_row`."""
    t = datetime_to_gpst(np.array([r[0] for r in rows]), "UTC")
    a = np.array([r[1:] for r in rows], dtype=float).reshape(-1, 10)
    fixes.t = t
    fixes.lat_deg, fixes.lon_deg, fixes.h_m = a[:, 0], a[:, 1], a[:, 2]
    fixes.quality = a[:, 3].astype(int)
    fixes.n_sats = a[:, 4].astype(int)
    h_std = a[:, 5] / np.sqrt(2.0)  # hAcc is horizontal: per axis
    fixes.std_enu_m = np.stack([h_std, h_std, a[:, 6]], axis=1)
    fixes.vel_enu_mps = a[:, 7:10]
    return fixes


def read_ubx(path: str | Path) -> GnssFixes:
    """Read the NAV-PVT epochs of a UBX log into :class:`GnssFixes`."""
    p = Path(path)
    fixes = GnssFixes(
        np.empty(0), np.empty(0), np.empty(0), np.empty(0), np.empty(0, int), source=p
    )
    rows, numbers, itow, counted = [], [], [], []
    for n, msg in _ubx_messages(p, fixes):
        if msg is None or getattr(msg, "identity", "") != "NAV-PVT":
            continue
        fixes.rows_read += 1
        row = pvt_row(msg)
        if isinstance(row, str):  # skipped and counted
            note_skip(fixes, row, f"message {n}")
            counted.append(n)
            continue
        numbers.append(n)
        itow.append(int(msg.iTOW))
        rows.append(row)
    if not rows:
        raise InputError(f"{p}: no NAV-PVT epochs with a valid time")
    _count_lost_epochs(fixes, np.array(itow), np.array(numbers), np.array(counted))
    pvt_fixes(rows, fixes)
    # in the log's order: repeats and time going back are the validation layer's
    fixes.lines, fixes.row_unit = np.array(numbers, dtype=np.int64), "message"
    return fixes


def _count_lost_epochs(
    fixes: GnssFixes, itow_ms: np.ndarray, numbers: np.ndarray, counted: np.ndarray
) -> None:
    """Count under ``lost_epoch`` the NAV-PVT epochs missing from the log's sequence: a frame
    whose bytes were damaged takes the frames after it with it until pyubx2 finds the next
    sync characters, and only the one error is reported. The receiver's epochs are regular
    (their ``iTOW`` [ms] on a grid of the median step), so a gap of m steps between two kept
    epochs lost m − 1 of them, less the NAV-PVT frames in it already counted (``counted``:
    their message numbers; ``numbers`` those of the kept epochs, in log order)."""
    d = np.diff(itow_ms)
    step = np.median(d[d > 0]) if (d > 0).any() else 0.0
    if step <= 0:
        return
    lost = 0
    for k in np.flatnonzero(d > 1.5 * step):
        missing = int(round(d[k] / step)) - 1
        inside = int(((counted > numbers[k]) & (counted < numbers[k + 1])).sum())
        lost += max(missing - inside, 0)
    if lost:
        fixes.skipped["lost_epoch"] = fixes.skipped.get("lost_epoch", 0) + lost
        fixes.first_skipped.setdefault("lost_epoch", f"a gap of epochs in {fixes.source}")


def _uint(v: bytes | int) -> int:
    """An unsigned little-endian field pyubx2 hands over as bytes (X types) or as int."""
    return int.from_bytes(v, "little") if isinstance(v, bytes | bytearray) else int(v)


def _signed24(v: int) -> int:
    """The 24-bit two's-complement ``dataField`` of an ESF measurement."""
    v &= 0xFFFFFF
    return v - (1 << 24) if v & 0x800000 else v


def _esf_entries(msg) -> list[tuple[int, int, int]]:
    """(sensor time tag, data type, signed data field) of each measurement in an ESF message.

    pyubx2 splits ESF-MEAS into ``dataField_NN``/``dataType_NN`` (its last entry, the
    calibrated time tag when ``calibTtagValid``, is left out: ``numMeas`` does not count it);
    ESF-RAW it hands over as 4-byte ``data_NN`` (bits 0–23 field, 24–31 type) and
    ``sTag_NN``, which are split here.
    """
    out = []
    if msg.identity == "ESF-RAW":
        i = 1
        while hasattr(msg, f"data_{i:02d}"):
            word = _uint(getattr(msg, f"data_{i:02d}"))
            tag = _uint(getattr(msg, f"sTag_{i:02d}"))
            out.append((tag, (word >> 24) & 0xFF, _signed24(word)))
            i += 1
    else:
        for i in range(1, int(msg.numMeas) + 1):
            field = getattr(msg, f"dataField_{i:02d}", None)
            if field is None:
                break
            out.append(
                (int(msg.timeTag), int(getattr(msg, f"dataType_{i:02d}")), _signed24(_uint(field)))
            )
    return out


def _sensor_time_base(
    p: Path, pvt_n: np.ndarray, pvt_t: np.ndarray, esf_n: np.ndarray, esf_tag: np.ndarray
) -> tuple[float, float, float, dict]:
    """GPST = t0 + b · (tag − tag0) from the order in which ESF and NAV-PVT messages arrive.

    A message read after the NAV-PVT of epoch T_k and before the next one is taken to hold a
    newest sample with T_k ≤ GPST ≤ T_{k+1}. The rate is the nominal 1 ms per tick when some
    offset keeps every message inside its interval, else the rate nearest to it that does (two
    small linear programmes bound the rates that do); the offset is the middle of the offsets
    that then do, and ``order_bound_s`` half their width. When no line keeps every message
    inside (latency jitter), the line that least violates the order is taken and
    ``order_violation_s`` says by how much.

    Parameters
    ----------
    pvt_n, pvt_t : ndarray (K,)
        Message number and GPST (s) of the NAV-PVT epochs with a valid time, increasing.
    esf_n, esf_tag : ndarray (M,)
        Message number and newest sensor time tag (ticks, unwrapped) of each ESF message.

    Returns
    -------
    t0, b, tag0, info
        GPST (s) at ``tag0``, seconds per tick, the reference tag, and the fit's description.
    """
    from scipy.optimize import linprog

    k = np.searchsorted(pvt_n, esf_n) - 1  # the NAV-PVT read last before each ESF message
    n_epochs = pvt_t.size
    ks = np.unique(k[(k >= 0) & (k + 1 < n_epochs)])
    if ks.size < 2:
        raise InputError(
            f"{p}: ESF messages between fewer than three NAV-PVT epochs with a valid time;"
            " cannot put the sensor time tags on GPST"
        )
    # per interval only its oldest and its newest message bind
    tag0, t_ref = float(esf_tag.min()), float(pvt_t[ks[0]])
    x = (esf_tag - tag0) * NOMINAL_TICK_S  # nominal seconds
    first = np.full(n_epochs + 1, np.inf)
    last = np.full(n_epochs + 1, -np.inf)
    np.minimum.at(first, k + 1, x)
    np.maximum.at(last, k + 1, x)
    has_lo = np.isfinite(first[1:])  # messages after epoch j: GPST >= T_j
    has_hi = np.isfinite(last[:-1])  # messages before epoch j: GPST <= T_j
    x_lo, x_hi = first[1:][has_lo], last[:-1][has_hi]
    t_lo, t_hi = (pvt_t - t_ref)[has_lo], (pvt_t - t_ref)[has_hi]
    # GPST − t_ref = a + r·x: −a − r·x_lo ≤ −t_lo and a + r·x_hi ≤ t_hi
    a_ub = np.concatenate(
        [np.stack([-np.ones_like(x_lo), -x_lo], 1), np.stack([np.ones_like(x_hi), x_hi], 1)]
    )
    b_ub = np.concatenate([-t_lo, t_hi])
    bounds = [(None, None), (1e-6, None)]
    r_min = linprog([0.0, 1.0], A_ub=a_ub, b_ub=b_ub, bounds=bounds)
    if r_min.status == 0:
        r_max = linprog([0.0, -1.0], A_ub=a_ub, b_ub=b_ub, bounds=bounds)
        r_hi = r_max.x[1] if r_max.status == 0 else np.inf
        r = float(np.clip(1.0, r_min.x[1], r_hi))
        a_lo, a_hi = float(np.max(t_lo - r * x_lo)), float(np.min(t_hi - r * x_hi))
        a, bound, violation = 0.5 * (a_lo + a_hi), 0.5 * max(a_hi - a_lo, 0.0), None
        rates = [float(r_min.x[1] - 1.0) * 1e6, float(r_hi - 1.0) * 1e6]
    else:  # no line keeps the order: the one that breaks it least (largest margin ρ < 0)
        margin = np.concatenate([np.ones_like(x_lo), np.ones_like(x_hi)])[:, None]
        res = linprog(
            [0.0, 0.0, -1.0],
            A_ub=np.hstack([a_ub, margin]),
            b_ub=b_ub,
            bounds=[*bounds, (None, None)],
        )
        if res.status != 0:
            raise InputError(f"{p}: cannot fit the ESF time tags to the NAV-PVT epochs")
        a, r, rho = (float(v) for v in res.x)
        bound, violation, rates = None, -rho, None
    info = {
        "imu_time_base": "ESF sensor time tags kept between their NAV-PVT epochs",
        "nav_pvt_intervals_used": int(ks.size),
        "sensor_tick_s": r * NOMINAL_TICK_S,
        "clock_rate_error_ppm": (r - 1.0) * 1e6,
        "clock_rates_consistent_ppm": rates,
        "order_bound_s": bound,
        "order_violation_s": violation,
    }
    return t_ref + a, r * NOMINAL_TICK_S, tag0, info


def _rows_by_tag(
    tag: np.ndarray, dtype: np.ndarray, value: np.ndarray, msg_of: np.ndarray, n_msgs: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ESF entries grouped by sensor time tag: the tags, one row of the six raw values
    (gyro x, y, z, accelerometer x, y, z) per tag, how often each axis came, and the first
    message each tag was seen in (for the skipped rows' report)."""
    axis = np.full(dtype.shape, -1)
    for code, j in ESF_GYRO.items():
        axis[dtype == code] = j
    for code, j in ESF_ACC.items():
        axis[dtype == code] = 3 + j
    used = axis >= 0
    tags, group = np.unique(tag[used], return_inverse=True)
    count = np.zeros((tags.size, 6), dtype=int)
    np.add.at(count, (group, axis[used]), 1)
    rows = np.zeros((tags.size, 6))
    rows[group, axis[used]] = value[used]
    first_msg = np.full(tags.size, n_msgs)
    np.minimum.at(first_msg, group, msg_of[used])
    return tags, rows, count, first_msg


def read_ubx_imu_timed(
    path: str | Path, cfg: ImuConfig | None = None, window_s: float | None = None
) -> tuple[ImuSamples, dict]:
    """Read the receiver's IMU samples of a UBX log, with a description of the time base.

    Parameters
    ----------
    path : str or Path
        The UBX log; it must also hold NAV-PVT epochs (with a valid time), the clock of the
        samples.
    cfg : ImuConfig, optional
        Only ``time_offset_s`` is used (added to the GPST of the samples); the UBX units are
        fixed, so ``acc_unit``/``gyro_unit`` do not apply.
    window_s : float, optional
        Fit the time base from the log's first ``window_s`` seconds of NAV-PVT epochs only
        (and the ESF messages read before the epoch that closes them), and choose ESF-RAW or
        ESF-MEAS from those messages — what a live stream can know when it must begin
        (:class:`EsfStream`, ``pfnav run --live-start``); None: from the whole log.

    Returns
    -------
    samples : ImuSamples
        GPST (s since 1980-01-06), specific force (m/s²) and angular rate (rad/s) on the
        receiver's sensor axes (``frame="sensor"``), one row per sensor time tag that carries
        all six axes, in tag order. ``rows_read`` counts the tags; tags missing an axis
        (``incomplete_sample``) or holding one twice (``repeated_axis``), and frames pyubx2
        cannot parse (``unparsed_frame``), are skipped and counted.
    info : dict
        The time base: ``sensor_tick_s`` and ``clock_rate_error_ppm`` (against 1 ms) taken,
        ``clock_rates_consistent_ppm`` (the range the stream's order allows),
        ``order_bound_s`` (or ``order_violation_s``), the messages read and ignored.

    Notes
    -----
    ESF-RAW is read when the log has any (every sample of the IMU, each block with its own
    ``sTtag``), else ESF-MEAS (``timeTag`` per message); the other kind is then not read.

    Time base. The tags count ms of the receiver's local time, which no message read here
    relates to GPS time (ESF-MEAS's ``calibTtag`` is local time too, and pyubx2 splits it like
    a data field), so GPST = a + b·tag is taken from the order of the stream: a message read
    after the NAV-PVT of epoch T_k and before that of T_{k+1} is taken to hold a newest sample
    between T_k and T_{k+1} (T: the epoch's UTC time with ``nano`` on GPST, as
    :func:`read_ubx` gives the fixes; iTOW agrees with it to the ms). b is the nominal 1 ms
    when some a keeps every message inside its interval, else the nearest rate that does; a
    is the middle of the offsets that keep them, and ``order_bound_s`` half their width
    (:func:`_sensor_time_base`). Pairing each message with the epoch read before it alone
    would make the samples early by half a NAV-PVT interval on average.

    Accuracy. The GPST of the samples is within ± ``order_bound_s`` of the truth: at worst
    half the spacing of the ESF messages (± 50 ms for 100 Hz in blocks of 10 samples whose
    phase stays locked to the GNSS epochs), less when the IMU's sample phase drifts across
    the epochs — plus an error the stream cannot show: the difference of the receiver's
    output latencies of NAV-PVT and of ESF (a NAV-PVT written 40 ms later than the ESF makes
    the samples 40 ms early; correct it with ``[imu] time_offset_s``). On the synthetic logs
    of ``tests/test_ubx_esf.py`` (20 s, 1 Hz NAV-PVT, blocks of 10 samples, equal
    latencies) the error is −40 ms at 100 Hz locked (bound 50 ms) and −7.5 ms at 104 Hz
    (bound 9.5 ms). The rates the order allows (``clock_rates_consistent_ppm``) narrow to
    about the ESF message spacing over the log's length (± 5000 ppm over those 20 s, ± 28 ppm
    over an hour). The tags wrap at 2³² (49.7 days of ms) and are unwrapped in stream order.
    ESF messages that carry no gyro or accelerometer data (wheel ticks, speed) are not read.
    """
    p = Path(path)
    samples = ImuSamples(np.empty(0), np.empty((0, 3)), np.empty((0, 3)), source=p)
    pvt_n, pvt_stamp, esf = [], [], {"ESF-RAW": [], "ESF-MEAS": []}
    n_pvt_invalid = 0
    for n, msg in _ubx_messages(p, samples):
        ident = getattr(msg, "identity", "") if msg is not None else ""
        if ident == "NAV-PVT":
            if msg.validDate and msg.validTime:
                try:
                    stamp = _pvt_stamp(msg)
                except ValueError:  # a date that is no date (corrupted inside its checksum)
                    note_skip(samples, "bad_time", f"NAV-PVT message {n}")
                    continue
                pvt_n.append(n)
                pvt_stamp.append(stamp)
            else:
                n_pvt_invalid += 1
        elif ident in esf:
            entries = [e for e in _esf_entries(msg) if e[1] in ESF_GYRO or e[1] in ESF_ACC]
            if entries:
                esf[ident].append((n, entries))
    if not esf["ESF-RAW"] and not esf["ESF-MEAS"]:
        raise InputError(f"{p}: no ESF-RAW or ESF-MEAS IMU messages")
    if not pvt_n:
        raise InputError(f"{p}: no NAV-PVT epochs with a valid time to put the IMU on GPST")
    pvt_n_fit, pvt_t_fit = _kept_epochs(np.array(pvt_n), np.array(pvt_stamp))
    n_close = math.inf  # the messages the time base and the kind are decided from: n < n_close
    if window_s is not None:
        pvt_n_fit, pvt_t_fit, n_close = _fit_window(pvt_n_fit, pvt_t_fit, window_s)
    kind = "ESF-RAW" if any(m < n_close for m, _ in esf["ESF-RAW"]) else "ESF-MEAS"
    msgs = esf[kind]
    if not any(m < n_close for m, _ in msgs):
        raise InputError(f"{p}: no ESF-RAW or ESF-MEAS IMU messages in the first "
                         f"{window_s:g} s of NAV-PVT epochs")  # fmt: skip

    # entries in stream order; tags unwrapped over the 32-bit counter
    msg_of = np.concatenate([np.full(len(e), j) for j, (_, e) in enumerate(msgs)])
    ent = np.array([x for _, e in msgs for x in e], dtype=np.int64).reshape(-1, 3)
    tag = np.unwrap(ent[:, 0].astype(float), period=2.0**32).round().astype(np.int64)
    dtype, value = ent[:, 1], ent[:, 2]
    esf_n = np.array([m for m, _ in msgs])
    esf_tag = np.full(len(msgs), np.iinfo(np.int64).min)
    np.maximum.at(esf_tag, msg_of, tag)

    pre = esf_n < n_close
    t0, b, tag0, info = _sensor_time_base(p, pvt_n_fit, pvt_t_fit, esf_n[pre], esf_tag[pre])

    tags, rows, count, first_msg = _rows_by_tag(tag, dtype, value, msg_of, len(msgs))
    samples.rows_read = int(tags.size)
    for reason, bad in (
        ("incomplete_sample", np.any(count == 0, axis=1)),
        ("repeated_axis", np.all(count > 0, axis=1) & np.any(count > 1, axis=1)),
    ):
        if bad.any():
            j = int(np.argmax(bad))
            samples.skipped[reason] = int(bad.sum())
            samples.first_skipped[reason] = (
                f"sensor time tag {tags[j]} (message {msgs[first_msg[j]][0]})"
            )
    good = np.all(count == 1, axis=1)
    if not good.any():
        raise InputError(f"{p}: no {kind} sample carries all six gyro and accelerometer axes")
    offset = 0.0 if cfg is None else float(cfg.time_offset_s)
    samples.t = t0 + b * (tags[good] - tag0).astype(float) + offset
    samples.w_rad_s = np.deg2rad(rows[good, 0:3] * GYRO_LSB_DEG_S)
    samples.f_m_s2 = rows[good, 3:6] * ACC_LSB_M_S2
    info.update(
        {
            "imu_messages": kind,
            "imu_messages_read": len(msgs),
            "esf_meas_ignored": len(esf["ESF-MEAS"]) if kind == "ESF-RAW" else 0,
            "nav_pvt_without_valid_time": n_pvt_invalid,
            "time_offset_s": offset,
            "time_base_window_s": window_s,
        }
    )
    return samples, info


def _kept_epochs(pvt_n: np.ndarray, stamp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The NAV-PVT epochs (message number, GPST [s]) later than every epoch before them —
    a repeated or backward epoch cannot bound the sensor's clock."""
    pvt_t = datetime_to_gpst(stamp, "UTC")
    keep = pvt_t > np.concatenate([[-np.inf], np.maximum.accumulate(pvt_t)[:-1]])
    return pvt_n[keep], pvt_t[keep]


def _fit_window(
    pvt_n: np.ndarray, pvt_t: np.ndarray, window_s: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """The epochs of the first ``window_s`` seconds, up to the first epoch at or after
    their end (which closes them), and that epoch's message number (inf when the log ends
    before it: every epoch)."""
    j = int(np.searchsorted(pvt_t, pvt_t[0] + window_s))
    if j >= pvt_t.size:
        return pvt_n, pvt_t, math.inf
    return pvt_n[: j + 1], pvt_t[: j + 1], float(pvt_n[j])


def _unwrap_tags(raw: np.ndarray, prev: int | None, offset: int) -> tuple[np.ndarray, int]:
    """32-bit sensor tags unwrapped in stream order, from the last raw tag before them and
    the wraps counted so far (as :func:`numpy.unwrap` with period 2³² does over the whole
    stream); returns the unwrapped tags and the wraps' offset after them."""
    step = np.diff(np.concatenate([[raw[0] if prev is None else prev], raw]))
    wraps = offset + np.cumsum(
        np.where(step < -(2**31), 2**32, 0) - np.where(step > 2**31, 2**32, 0)
    )
    return raw + wraps, int(wraps[-1])


class EsfStream:
    """The receiver's IMU out of a UBX stream as it arrives, on GPST, causally.

    The stream's messages are handed over in order (:meth:`pvt`, :meth:`esf`). Until the
    NAV-PVT epochs span ``window_s`` seconds, the ESF messages are held; then the time base
    is fitted from them exactly as :func:`read_ubx_imu_timed` with the same ``window_s``
    fits it (:func:`_sensor_time_base` on the same messages), ESF-RAW or ESF-MEAS chosen from
    them, and frozen: the held samples and every later one are put on GPST with it. A
    sensor time tag is complete once a later message's tags have passed it; its six axes
    make one sample (``incomplete_sample``, ``repeated_axis`` skipped and counted as the file
    reader does; an entry arriving for a tag already passed, ``late_sample``, counted by tag; tags
    that go back more than :data:`TAG_RESET_TICKS`, a receiver's restart, end the stream with
    one line). On a stream in
    tag order the samples equal the file reader's with the same window, bit for bit
    (``tests/test_ubx_esf.py``).

    Parameters
    ----------
    source : str
        The stream's name, for messages.
    window_s : float
        The seconds of NAV-PVT epochs the time base is fitted from.
    offset_s : float
        ``[imu] time_offset_s``, added to the samples' GPST [s].
    """

    def __init__(self, source: str, window_s: float, offset_s: float = 0.0) -> None:
        self.source, self.window_s, self.offset_s = source, float(window_s), float(offset_s)
        self.skipped: dict[str, int] = {}
        self.pvt_n: list[int] = []
        self.pvt_stamp: list = []
        self.t_first: float | None = None  # GPST of the first epoch [s]
        self.held: dict[str, list] = {"ESF-RAW": [], "ESF-MEAS": []}  # (n, entries (m, 3))
        self.wrap: dict[str, tuple] = {"ESF-RAW": (None, 0), "ESF-MEAS": (None, 0)}
        self.kind: str | None = None
        self.base: tuple[float, float, float] | None = None  # t0, b, tag0 of the fit
        self.info: dict | None = None
        self.pending = np.empty((0, 3), np.int64)  # entries of tags not yet complete
        self.passed = -(2**62)  # the newest tag made a sample (or skipped)
        self.messages = 0

    def _skip(self, why: str, n: int = 1) -> None:
        if n:
            self.skipped[why] = self.skipped.get(why, 0) + int(n)

    def pvt(self, n: int, msg) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """A NAV-PVT message (number ``n`` in the stream): the samples it releases."""
        if self.base is not None or not (msg.validDate and msg.validTime):
            return []
        try:
            stamp = _pvt_stamp(msg)
        except ValueError:
            self._skip("bad_time")
            return []
        t = float(datetime_to_gpst(np.array([stamp]), "UTC")[0])
        self.pvt_n.append(n)
        self.pvt_stamp.append(stamp)
        self.t_first = t if self.t_first is None else self.t_first
        if t >= self.t_first + self.window_s:
            return self._fit(float(n))
        return []

    def esf(self, n: int, msg) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """An ESF-RAW or ESF-MEAS message (number ``n``): the samples it completes."""
        ident = msg.identity
        entries = [e for e in _esf_entries(msg) if e[1] in ESF_GYRO or e[1] in ESF_ACC]
        if not entries:
            return []
        if self.kind is not None and ident != self.kind:
            self._skip("esf_other_kind")  # the file reader reads one kind, as here
            return []
        ent = np.array(entries, dtype=np.int64).reshape(-1, 3)
        ent[:, 0], wraps = _unwrap_tags(ent[:, 0], *self.wrap[ident])
        self.wrap[ident] = (int(entries[-1][0]), wraps)
        if self.base is not None and int(ent[:, 0].max()) < self.passed - TAG_RESET_TICKS:
            raise InputError(
                f"{self.source}: the ESF sensor time tags went back "
                f"{(self.passed - int(ent[:, 0].max())) * NOMINAL_TICK_S:.1f} s (the receiver "
                "restarted?): the time base fitted at the start no longer holds"
            )
        self.messages += 1
        if self.base is None:
            self.held[ident].append((n, ent))
            return []
        return self._take(ent, int(ent[:, 0].min()))

    def flush(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The stream has ended: the time base from what came (if not fitted yet), every
        held tag made a sample."""
        if self.base is None and not self.pvt_n:
            if self.messages:
                raise InputError(f"{self.source}: {self.messages} ESF messages but no NAV-PVT "
                                 "epochs with a valid time to put the IMU on GPST")  # fmt: skip
            return []
        out = self._fit(math.inf) if self.base is None else []
        if self.base is not None:
            out += self._take(np.empty((0, 3), np.int64), 0, final=True)
        return out

    def _fit(self, n_close: float) -> list:
        p = Path(self.source)
        pvt_n, pvt_t = _kept_epochs(np.array(self.pvt_n), np.array(self.pvt_stamp))
        # every held message came before the closing epoch (n < n_close)
        self.kind = "ESF-RAW" if self.held["ESF-RAW"] else "ESF-MEAS"
        msgs = self.held[self.kind]
        if not msgs:
            raise InputError(f"{p}: no ESF-RAW or ESF-MEAS IMU messages in the first "
                             f"{self.window_s:g} s of NAV-PVT epochs")  # fmt: skip
        esf_n = np.array([m for m, _ in msgs])
        esf_tag = np.array([int(e[:, 0].max()) for _, e in msgs])
        t0, b, tag0, info = _sensor_time_base(p, pvt_n, pvt_t, esf_n, esf_tag)
        self.base = (t0, b, tag0)
        other = "ESF-MEAS" if self.kind == "ESF-RAW" else "ESF-RAW"
        self._skip("esf_other_kind", len(self.held[other]))
        info.update({"imu_messages": self.kind, "time_offset_s": self.offset_s,
                     "time_base_window_s": self.window_s})  # fmt: skip
        self.info = info
        self.held = {"ESF-RAW": [], "ESF-MEAS": []}
        ent = np.concatenate([e for _, e in msgs])
        return self._take(ent, int(msgs[-1][1][:, 0].min()), final=n_close == math.inf)

    def _take(self, ent: np.ndarray, cut: int, final: bool = False) -> list:
        """Add ``ent`` to the pending entries and make a sample of every tag before ``cut``
        (the newest message's first tag; every tag when ``final``)."""
        late = ent[:, 0] <= self.passed
        self._skip("late_sample", int(np.unique(ent[late, 0]).size))  # tags, as the others
        pending = np.concatenate([self.pending, ent[~late]])
        done = np.ones(len(pending), bool) if final else pending[:, 0] < cut
        self.pending = pending[~done]
        if not done.any():
            return []
        d = pending[done]
        tags, rows, count, _ = _rows_by_tag(d[:, 0], d[:, 1], d[:, 2], np.zeros(len(d), int), 1)
        self.passed = int(tags[-1])
        self._skip("incomplete_sample", int(np.any(count == 0, axis=1).sum()))
        self._skip(
            "repeated_axis", int((np.all(count > 0, axis=1) & np.any(count > 1, axis=1)).sum())
        )
        good = np.all(count == 1, axis=1)
        if not good.any():
            return []
        t0, b, tag0 = self.base
        t = t0 + b * (tags[good] - tag0).astype(float) + self.offset_s
        w = np.deg2rad(rows[good, 0:3] * GYRO_LSB_DEG_S)
        f = rows[good, 3:6] * ACC_LSB_M_S2
        return [(t, f, w)]


def read_ubx_imu(path: str | Path, cfg: ImuConfig | None = None) -> ImuSamples:
    """The receiver's IMU samples of a UBX log (see :func:`read_ubx_imu_timed`)."""
    return read_ubx_imu_timed(path, cfg)[0]


def pvt_frames(fixes: GnssFixes) -> list[bytes]:
    """The fixes as a u-blox receiver sends them: one NAV-PVT frame each (pyubx2's
    encoding; UTC by the leap seconds, positions to its 1e-7° and 1 mm, velocities to
    1 mm/s), for a simulated receiver's stream (``pfnav live`` over TCP or serial in the
    tests and benchmarks). Quality 1 is written as RTK fixed, 2 float, 5 single."""
    from pyubx2 import GET, UBXMessage

    from pfnav.io.gnsstime import gpst_to_datetime, leap_seconds

    out = []
    n = len(fixes)
    # a σ not known: [strapdown] gnss_sigma_m's default, as a reader of the fixes takes it
    std = np.full((n, 3), 2.5) if fixes.std_enu_m is None else fixes.std_enu_m
    std = np.nan_to_num(std, nan=2.5)
    vel = np.zeros((n, 3)) if fixes.vel_enu_mps is None else np.nan_to_num(fixes.vel_enu_mps)

    def e7(deg: float) -> float:
        # pyubx2 truncates value/1e-7 to an integer: half a step past the nearest one
        # rounds instead
        m = round(deg * 1e7)
        return (m + math.copysign(0.5, m)) * 1e-7

    for k in range(n):
        t = float(fixes.t[k])
        # GPS − UTC at the UTC instant (looked up again there: right in a leap's 18 s too)
        leap = leap_seconds(gpst_to_datetime(np.array([t]))[0])
        leap = leap_seconds(gpst_to_datetime(np.array([t - leap]))[0])
        utc_ns = int(round((t - leap) * 1e9))
        when = np.datetime64("1980-01-06T00:00:00", "ns") + np.timedelta64(utc_ns, "ns")
        whole = when.astype("datetime64[s]")
        d = whole.astype(object)
        carr = {1: 2, 2: 1}.get(int(fixes.quality[k]), 0)
        msg = UBXMessage(
            "NAV", "NAV-PVT", GET,
            iTOW=int(round((t % (7 * 86400)) * 1000)) % (7 * 86400 * 1000),
            year=d.year, month=d.month, day=d.day, hour=d.hour, min=d.minute, second=d.second,
            validDate=1, validTime=1, fullyResolved=1,
            nano=int((when - whole).astype("timedelta64[ns]").astype(np.int64)),
            fixType=3, gnssFixOk=1, carrSoln=carr,
            numSV=int(fixes.n_sats[k]) if fixes.n_sats is not None else 12,
            lon=e7(float(fixes.lon_deg[k])), lat=e7(float(fixes.lat_deg[k])),
            height=int(round(fixes.h_m[k] * 1000.0)), hMSL=int(round(fixes.h_m[k] * 1000.0)),
            hAcc=int(round(math.hypot(std[k, 0], std[k, 1]) * 1000.0)),
            vAcc=int(round(std[k, 2] * 1000.0)),
            velN=int(round(vel[k, 1] * 1000.0)), velE=int(round(vel[k, 0] * 1000.0)),
            velD=int(round(-vel[k, 2] * 1000.0)),
        )  # fmt: skip
        out.append(msg.serialize())
    return out
