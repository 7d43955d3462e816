"""A live stream's bytes and what they say: where they come from (a TCP port pfnav connects
to, a serial port, a file replayed), the reconnection when a connection drops, and the
parsers that cut the bytes into samples — u-blox UBX frames (NAV-PVT fixes, parsed by
pyubx2), and an IMU's CSV lines (pfnav's generic CSV, ``[imu]`` units and columns).

What cannot be read is skipped and counted, never fatal: bytes between frames
(``garbled_bytes``), a frame whose checksum fails (``bad_checksum``), a line that is no
sample (``garbled_line``). A dropped connection is reconnected (``reconnects``, and the
seconds without data in ``gap_s``)."""

from __future__ import annotations

import math
import queue
import re
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np

from pfnav.config import ImuConfig
from pfnav.io.records import GnssFixes
from pfnav.io.tables import InputError
from pfnav.units import G0

UBX_SYNC = b"\xb5\x62"
MAX_UBX_PAYLOAD = 8192  # bytes: longer is no frame (a sync pair inside garbage)
NMEA_MAX = 100  # bytes: NMEA 0183's longest sentence is 82
NMEA_SENTENCE = re.compile(rb"\$[A-Z]{5}[^$\r\n]{0,90}\*[0-9A-F]{2}\r?\n")


@dataclass
class Endpoint:
    """Where a stream comes from: ``tcp`` (host, port: pfnav connects as a client),
    ``serial`` (device, baud) or ``file`` (a path, replayed)."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 115200
    path: Path | None = None

    def __str__(self) -> str:
        if self.kind == "tcp":
            return f"tcp://{self.host}:{self.port}"
        if self.kind == "serial":
            return f"serial://{self.device}?baud={self.baud}"
        return str(self.path)


def parse_endpoint(spec: str) -> Endpoint:
    """``tcp://host:port``, ``serial:///dev/ttyACM0?baud=115200`` or a file's path.

    Raises
    ------
    InputError
        A URL of another scheme, or without its port or device."""
    if "://" not in spec:
        return Endpoint("file", path=Path(spec))
    u = urlparse(spec)
    if u.scheme == "tcp":
        if not u.hostname or u.port is None:
            raise InputError(f"{spec}: a TCP stream is tcp://HOST:PORT")
        return Endpoint("tcp", host=u.hostname, port=int(u.port))
    if u.scheme == "serial":
        if not u.path:
            raise InputError(f"{spec}: a serial port is serial:///dev/ttyACM0?baud=115200")
        q = parse_qs(u.query)
        try:
            baud = int(q.get("baud", ["115200"])[0])
        except ValueError:
            raise InputError(f"{spec}: baud must be a whole number") from None
        return Endpoint("serial", device=u.path, baud=baud)
    raise InputError(f"{spec}: a stream is tcp://HOST:PORT, serial://DEVICE?baud=N or a file")


class Connection:
    """One stream's byte source, reconnected when it drops: :meth:`read` returns the bytes
    that have arrived (b"" after ``timeout_s`` without any), or None once the stream is
    gone for good (closed and not back within ``reconnect_s``)."""

    def __init__(self, ep: Endpoint, reconnect_s: float = 10.0, timeout_s: float = 0.05):
        self.ep, self.reconnect_s, self.timeout_s = ep, reconnect_s, timeout_s
        self.handle = None
        self.reconnects = 0
        self.gap_s = 0.0
        self.connected_once = False
        self._lost_at: float | None = None
        self.on_open = None  # told (the text) each time the stream is (re)connected

    def _open(self) -> bool:
        try:
            if self.ep.kind == "tcp":
                s = socket.create_connection((self.ep.host, self.ep.port), timeout=1.0)
                s.settimeout(self.timeout_s)
                self.handle = s
            else:
                import serial

                self.handle = serial.Serial(self.ep.device, self.ep.baud, timeout=self.timeout_s)
        except (OSError, ValueError) as e:  # serial.SerialException is an OSError
            self.why = str(e)
            return False
        text = f"{self.ep}: connected"
        if self.connected_once:  # a reconnection: the time it was gone is a gap
            self.reconnects += 1
            gap = time.monotonic() - (self._lost_at or time.monotonic())
            self.gap_s += gap
            text = f"{self.ep}: reconnected after {gap:.2f} s"
        self._lost_at = None
        self.connected_once = True
        if self.on_open is not None:
            self.on_open(text)
        return True

    def _drop(self) -> None:
        try:
            self.handle.close()
        except OSError:
            pass
        self.handle = None
        self._lost_at = time.monotonic()

    def read(self, stop: threading.Event) -> bytes | None:
        if self.handle is None:
            since = self._lost_at if self._lost_at is not None else time.monotonic()
            self._lost_at = since
            while not self._open():
                if stop.is_set() or time.monotonic() - since > self.reconnect_s:
                    return None
                time.sleep(0.05)
        try:
            if self.ep.kind == "tcp":
                data = self.handle.recv(65536)
                if not data:  # the peer closed the connection
                    self._drop()
                return data
            n = max(1, self.handle.in_waiting)
            return self.handle.read(n)
        except TimeoutError:
            return b""
        except OSError:
            self._drop()
            return b""

    def close(self) -> None:
        if self.handle is not None:
            try:
                self.handle.close()
            except OSError:
                pass
            self.handle = None


@dataclass
class Counts:
    """What a parser skipped, by reason."""

    skipped: dict[str, int] = field(default_factory=dict)

    def skip(self, why: str, n: int = 1) -> None:
        if n:
            self.skipped[why] = self.skipped.get(why, 0) + int(n)


class UbxParser:
    """UBX frames out of a byte stream: NAV-PVT epochs to fixes (:func:`pfnav.io.ubx.pvt_row`,
    the file reader's own conversion) and, given an ``esf`` (:class:`pfnav.io.ubx.EsfStream`),
    the receiver's ESF IMU messages to samples on GPST; NMEA sentences and other messages
    among them are passed over (``other_messages``). ``fixes=False``: an IMU's stream whose
    NAV-PVT epochs only time its samples (the fixes come from another stream)."""

    def __init__(self, source: str, esf=None, fixes: bool = True) -> None:
        self.buf = bytearray()
        self.counts = Counts()
        self.source = source
        self.messages = 0
        self.esf, self.fixes = esf, fixes
        self.timed = False  # the ESF time base said (an "imu-time" item)

    def feed(self, data: bytes) -> list[GnssFixes]:
        """The fixes in ``data`` (the IMU samples, if any, are in :meth:`items`)."""
        return [p for k, p in self.items(data) if k == "fixes"]

    def flush(self) -> list[tuple[str, object]]:
        """The stream has ended: the IMU samples still held."""
        return self._imu(self.esf.flush()) if self.esf is not None else []

    def skipped(self) -> dict[str, int]:
        return {**self.counts.skipped, **(self.esf.skipped if self.esf is not None else {})}

    def _imu(self, got: list) -> list[tuple[str, object]]:
        out = []
        if not self.timed and self.esf.info is not None:
            self.timed = True
            out.append(("imu-time", dict(self.esf.info)))
        return out + [("imu", x) for x in got]

    def items(self, data: bytes) -> list[tuple[str, object]]:
        """What ``data`` completes, in stream order: ``("fixes", GnssFixes)``, ``("imu", (t,
        f, w))`` and once ``("imu-time", info)`` (the ESF time base, before its samples)."""
        from pyubx2 import UBXReader

        from pfnav.io.ubx import pvt_fixes, pvt_row

        self.buf += data
        out = []
        while True:
            i = self.buf.find(UBX_SYNC)
            if i < 0:
                # keep what may begin a frame (a last 0xb5) or a sentence (from a '$')
                cut = len(self.buf) - (1 if self.buf[-1:] == UBX_SYNC[:1] else 0)
                d = self.buf.rfind(b"$", max(0, len(self.buf) - NMEA_MAX))
                if d >= 0 and b"\n" not in self.buf[d:]:
                    cut = min(cut, d)
                self._pass_over(bytes(self.buf[:cut]))
                del self.buf[:cut]
                break
            if i > 0:
                self._pass_over(bytes(self.buf[:i]))
                del self.buf[:i]
            if len(self.buf) < 6:
                break
            length = int.from_bytes(self.buf[4:6], "little")
            if length > MAX_UBX_PAYLOAD:
                self.counts.skip("garbled_bytes", 2)
                del self.buf[:2]
                continue
            if len(self.buf) < length + 8:
                break
            raw = bytes(self.buf[: length + 8])
            ck_a = ck_b = 0
            for b in raw[2:-2]:
                ck_a = (ck_a + b) & 0xFF
                ck_b = (ck_b + ck_a) & 0xFF
            if raw[-2] != ck_a or raw[-1] != ck_b:
                # a sync pair inside garbage, or a frame damaged in transit: step past it
                self.counts.skip("bad_checksum")
                del self.buf[:2]
                continue
            del self.buf[: length + 8]
            self.messages += 1
            try:
                msg = UBXReader.parse(raw)
            except Exception:  # pyubx2 raises its own kinds on a payload it cannot read
                self.counts.skip("unparsed_frame")
                continue
            ident = getattr(msg, "identity", "")
            if self.esf is not None and ident in ("ESF-RAW", "ESF-MEAS"):
                out += self._imu(self.esf.esf(self.messages, msg))
                continue
            if ident != "NAV-PVT":
                self.counts.skip("other_messages")
                continue
            if self.esf is not None:
                out += self._imu(self.esf.pvt(self.messages, msg))
            if not self.fixes:
                continue
            row = pvt_row(msg)
            if isinstance(row, str):
                self.counts.skip(row)
                continue
            fx = GnssFixes(
                np.empty(0), np.empty(0), np.empty(0), np.empty(0), np.empty(0, int),
                source=self.source,
            )  # fmt: skip
            out.append(("fixes", pvt_fixes([row], fx)))
        return out

    def _pass_over(self, chunk: bytes) -> None:
        """Bytes between frames: a receiver's NMEA sentences (``nmea_sentences``, passed
        over: the NAV-PVT is the fix) or damage (``garbled_bytes``)."""
        if not chunk:
            return
        good = NMEA_SENTENCE.findall(chunk)
        self.counts.skip("nmea_sentences", len(good))
        self.counts.skip("garbled_bytes", len(chunk) - sum(len(g) for g in good))


class NmeaParser:
    """NMEA 0183 epochs out of a byte stream (``[gnss] format = "nmea"``): each GGA with
    the RMC (date, speed and course) and GST (σ) of its time of day, as the file reader
    (:func:`pfnav.io.nmea.read_nmea`) joins them. An epoch is sent once it holds every kind
    of sentence the stream has shown (a receiver sends them in a burst), or when a later
    epoch begins; epochs before the first RMC wait for its date. A GGA without a fix is
    skipped (``no_fix``), as is one older than the last (``stale_sentence``)."""

    def __init__(self, source: str, date_hint=None) -> None:
        self.buf = bytearray()
        self.counts = Counts()
        self.source = source
        # without an RMC, the date of the day that puts the fixes nearest the IMU's time
        # (GPST [s] from this callable, None until known), as the file reader takes it
        self.date_hint = date_hint
        self.epochs: dict = {}  # time of day -> what its sentences said, in arrival order
        self.kinds: set[str] = set()  # GGA, and "vel"/"std" once the stream has shown them
        self.date = None
        self.last_tod = None
        self.last_sent = None

    def items(self, data: bytes) -> list[tuple[str, object]]:
        return [("fixes", fx) for fx in self.feed(data)]

    def feed(self, data: bytes) -> list[GnssFixes]:
        import pynmea2

        from pfnav.io.nmea import GGA_TO_Q

        self.buf += data
        j = self.buf.rfind(b"\n")
        if j < 0:
            if len(self.buf) > 4 * NMEA_MAX:  # no line end for this long: no NMEA
                self.counts.skip("garbled_bytes", len(self.buf))
                self.buf.clear()
            return []
        block = bytes(self.buf[: j + 1])
        del self.buf[: j + 1]
        out: list[GnssFixes] = []
        for raw in block.split(b"\n"):
            ln = raw.strip()
            k = ln.find(b"$")
            if k < 0:
                self.counts.skip("garbled_bytes", len(raw) + 1 if raw else 0)
                continue
            if k > 0:
                self.counts.skip("garbled_bytes", k)
            try:
                msg = pynmea2.parse(ln[k:].decode("ascii"), check=True)
            except pynmea2.ChecksumError:
                self.counts.skip("bad_checksum")
                continue
            except (pynmea2.ParseError, ValueError, AttributeError, UnicodeDecodeError):
                self.counts.skip("malformed_sentence")
                continue
            try:
                self._sentence(msg, GGA_TO_Q)
            except (TypeError, ValueError):
                self.counts.skip("malformed_sentence")
            out += self._ready()
        return out

    def _epoch(self, tod) -> dict:
        if tod not in self.epochs:
            self.epochs[tod] = {}
        return self.epochs[tod]

    def _sentence(self, msg, gga_to_q) -> None:
        from pfnav.io.nmea import rmc_velocity

        kind = getattr(msg, "sentence_type", "")
        if kind == "GGA":
            if not msg.gps_qual or msg.latitude is None or msg.timestamp is None:
                self.counts.skip("no_fix")
                return
            tod = msg.timestamp.replace(tzinfo=None)
            last = self.last_tod
            if last is not None and tod < last and _tod_s(last) - _tod_s(tod) < 43200:
                self.counts.skip("stale_sentence")
                return
            sep = float(msg.geo_sep) if msg.geo_sep not in (None, "") else 0.0
            self._epoch(tod).update(
                lat=float(msg.latitude), lon=float(msg.longitude),
                h=float(msg.altitude) + sep, q=gga_to_q.get(int(msg.gps_qual), 0),
                ns=int(msg.num_sats or 0), gga=True,
            )  # fmt: skip
            self.last_tod = tod
        elif kind == "RMC" and msg.timestamp is not None and msg.datestamp is not None:
            tod = msg.timestamp.replace(tzinfo=None)
            ep = self._epoch(tod)
            ep["date"] = msg.datestamp
            self.kinds.add("vel")
            ep.update(rmc_velocity(msg) or {})
            ep["rmc"] = True
        elif kind == "GST" and msg.timestamp is not None and msg.std_dev_latitude is not None:
            tod = msg.timestamp.replace(tzinfo=None)
            self.kinds.add("std")
            self._epoch(tod)["std"] = (
                float(msg.std_dev_longitude),
                float(msg.std_dev_latitude),
                float(msg.std_dev_altitude),
            )

    def _ready(self) -> list[GnssFixes]:
        """The epochs that can be sent: complete ones, and any older than the newest GGA."""
        import datetime as dt

        from pfnav.io.gnsstime import datetime_to_gpst
        from pfnav.io.nmea import nominal_sigma

        out = []
        for tod in list(self.epochs):  # in arrival order (a day's end comes before midnight)
            ep = self.epochs[tod]
            if "date" in ep:
                self.date = ep["date"]
            complete = (
                ep.get("gga")
                and ("rmc" in ep or "vel" not in self.kinds)
                and ("std" in ep or "std" not in self.kinds)
            )
            # older than the newest GGA, across midnight too
            older = self.last_tod is not None and _tod_diff(tod, self.last_tod) < 0
            if not (complete or older):
                break
            if not ep.get("gga"):  # an RMC or GST without its GGA: nothing to send
                del self.epochs[tod]
                continue
            if self.date is None and "vel" not in self.kinds and self.date_hint is not None:
                from pfnav.io.nmea import _date_near

                hint = self.date_hint()
                if hint is not None:  # no RMC in this stream: the IMU's day
                    self.date = _date_near(tod, hint)
            if self.date is None:
                if len(self.epochs) > 100:
                    self.counts.skipped["waiting_for_a_date"] = len(self.epochs)
                break  # the date comes with the first RMC (or the IMU's first sample)
            date = self.date
            if self.last_sent is not None and tod < self.last_sent and "date" not in ep:
                date = date + dt.timedelta(days=1)  # midnight
                self.date = date
            del self.epochs[tod]
            self.last_sent = tod
            stamp = np.datetime64(dt.datetime.combine(date, tod), "ns")
            fx = GnssFixes(
                datetime_to_gpst(np.array([stamp]), "UTC"), np.array([ep["lat"]]),
                np.array([ep["lon"]]), np.array([ep["h"]]), np.array([ep["q"]]),
                source=self.source,
            )  # fmt: skip
            fx.n_sats = np.array([ep["ns"]])
            if "std" in self.kinds:
                fx.std_enu_m = np.array([ep.get("std", (np.nan,) * 3)])
            else:  # no GST: the quality's class, as the file reader gives it
                fx.std_enu_m = nominal_sigma(fx.quality)
            if "vel" in self.kinds:
                fx.vel_enu_mps = np.array([ep.get("vel", (np.nan,) * 3)])
                fx.vel_std_enu_mps = np.array([ep.get("vstd", (np.nan,) * 3)])
            out.append(fx)
        return out


def _tod_s(tod) -> float:
    return tod.hour * 3600.0 + tod.minute * 60.0 + tod.second + tod.microsecond * 1e-6


def _tod_diff(a, b) -> float:
    """``a − b`` between two times of day [s], wrapped to (−12 h, 12 h]: 00:00:01 is two
    seconds after 23:59:59."""
    d = (_tod_s(a) - _tod_s(b)) % 86400.0
    return d - 86400.0 if d > 43200.0 else d


class ImuLineParser:
    """An IMU's CSV lines (pfnav's generic CSV: ``[imu] csv_columns``, time unit and origin,
    units and the config's time offset, as :func:`pfnav.io.imu_logs.read_generic_csv` reads
    a file) out of a byte stream, as arrays of GPST [s], specific force [m/s²] and angular
    rate [rad/s] on the sensor's axes."""

    def __init__(self, cfg: ImuConfig) -> None:
        self.cfg = cfg
        self.buf = bytearray()
        self.counts = Counts()
        self.lines = 0
        # the fields in [imu] csv_columns' order: as they stand, until a header says where
        self.order = list(range(7))

    def items(self, data: bytes) -> list[tuple[str, object]]:
        got = self.feed(data)
        return [] if got is None else [("imu", got)]

    def feed(self, data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        self.buf += data
        j = self.buf.rfind(b"\n")
        if j < 0:
            return None
        block = bytes(self.buf[: j + 1])
        del self.buf[: j + 1]
        rows = []
        for ln in block.splitlines():
            ln = ln.strip()
            if not ln:
                continue
            self.lines += 1
            parts = ln.split(b",")
            if len(parts) != 7:
                self.counts.skip("garbled_line")
                continue
            try:
                row = [float(parts[i]) for i in self.order]
            except ValueError:
                names = [p.strip().decode("ascii", "replace") for p in parts]
                if set(self.cfg.csv_columns) <= set(names):
                    # a header: the columns by their names, as the file reader takes them
                    self.order = [names.index(c) for c in self.cfg.csv_columns]
                    self.counts.skip("header")
                else:
                    self.counts.skip("garbled_line")
                continue
            if not all(math.isfinite(x) for x in row):
                self.counts.skip("nonfinite_value")
                continue
            rows.append(row)
        if not rows:
            return None
        a = np.array(rows)
        c = self.cfg
        f = a[:, 1:4] * (G0 if c.acc_unit == "g" else 1.0)
        w = a[:, 4:7] * (np.pi / 180.0 if c.gyro_unit == "deg/s" else 1.0)
        t = c.csv_time_origin_gpst_s + a[:, 0] * c.csv_time_unit_s + c.time_offset_s
        return t, f, w


class ImuStreamParser:
    """An IMU stream of ``[imu] format = "auto"``: the receiver's UBX (ESF messages, timed by
    its NAV-PVT epochs) when its first bytes hold UBX sync characters, else CSV lines."""

    def __init__(self, cfg: ImuConfig, source: str, window_s: float) -> None:
        self.cfg, self.source, self.window_s = cfg, source, window_s
        self.head = bytearray()
        self.parser = None
        self.counts = Counts()

    def _choose(self) -> None:
        if UBX_SYNC in self.head:
            from pfnav.io.ubx import EsfStream

            esf = EsfStream(self.source, self.window_s, self.cfg.time_offset_s)
            self.parser = UbxParser(self.source, esf, fixes=False)
        else:
            self.parser = ImuLineParser(self.cfg)
        self.counts = self.parser.counts

    def _decided(self) -> bool:
        """UBX once a sync pair is seen; CSV once a whole line of text is (a newline inside
        a binary payload is no line of text); after 4 KB of neither, CSV (its damage
        counted)."""
        if UBX_SYNC in self.head or len(self.head) >= 4096:
            return True
        j = self.head.find(b"\n")
        line = self.head[:j]
        return j >= 8 and b"," in line and all(32 <= b < 127 or b in (9, 13) for b in line)

    def items(self, data: bytes) -> list[tuple[str, object]]:
        if self.parser is None:
            self.head += data
            if not self._decided():
                return []
            self._choose()
            data, self.head = bytes(self.head), bytearray()
        return self.parser.items(data)

    def flush(self) -> list[tuple[str, object]]:
        if self.parser is None and self.head:
            self._choose()
            out = self.parser.items(bytes(self.head))
            return out + getattr(self.parser, "flush", list)()
        return getattr(self.parser, "flush", list)() if self.parser is not None else []

    def skipped(self) -> dict[str, int]:
        inner = getattr(self.parser, "skipped", None)
        return inner() if inner is not None else dict(self.counts.skipped)


class StreamThread(threading.Thread):
    """Reads one stream into ``q`` as ``(kind, payload, arrival [ns])`` items: kind "imu"
    (t, f, w), "fixes" (GnssFixes) or "imu-time" (a UBX IMU's time base); "<kind>-end" for
    each of ``ends`` (the kinds the stream carries) once it is gone for good."""

    def __init__(
        self, kind: str, conn: Connection, parser, q: queue.Queue, ends: tuple = ()
    ) -> None:
        super().__init__(daemon=True, name=f"pfnav-live-{kind}")
        self.kind, self.conn, self.parser, self.q = kind, conn, parser, q
        self.ends = ends or (kind,)
        conn.on_open = lambda text: q.put(("info", f"the {kind} stream, {text}", 0))
        self.stop = threading.Event()
        self.bytes = 0
        self.last_data = time.monotonic()

    def run(self) -> None:
        self.error = None
        try:
            while not self.stop.is_set():
                data = self.conn.read(self.stop)
                if data is None:
                    if not self.conn.connected_once and not self.stop.is_set():
                        why = getattr(self.conn, "why", "no answer")
                        self.q.put(("error", f"{self.conn.ep}: could not connect within "
                                    f"{self.conn.reconnect_s:g} s ({why})",
                                    time.perf_counter_ns()))  # fmt: skip
                    break
                if not data:
                    continue
                now = time.perf_counter_ns()
                self.bytes += len(data)
                self.last_data = time.monotonic()
                for item in self.parser.items(data):
                    self.q.put((*item, now))
            if self.error is None and not self.stop.is_set():
                # the stream has ended: what its parser still holds (a UBX IMU's last tags)
                for item in getattr(self.parser, "flush", list)():
                    self.q.put((*item, time.perf_counter_ns()))
        except Exception as e:  # a parser's bug must not end the stream in silence
            self.error = f"{type(e).__name__}: {e}"
            self.q.put(("error", f"{self.conn.ep}: the {self.kind} stream stopped: {self.error}",
                        time.perf_counter_ns()))  # fmt: skip
        finally:
            self.conn.close()
            for kind in self.ends:
                self.q.put((kind + "-end", None, time.perf_counter_ns()))

    def counts(self) -> dict:
        return {
            "bytes": self.bytes,
            "reconnects": self.conn.reconnects,
            "gap_s": round(self.conn.gap_s, 3),
            "skipped": (
                self.parser.skipped()
                if hasattr(self.parser, "skipped")
                else dict(self.parser.counts.skipped)
            ),  # fmt: skip
            "error": self.error,
        }
