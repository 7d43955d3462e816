"""``pfnav live``: a receiver and an IMU fused as their samples arrive.

Each input is a stream (:mod:`pfnav.live.streams`: TCP, serial) read by a thread of its
own, or a file replayed (:class:`FileReplay`: as fast as it is read, or at its own pace);
the main thread takes what has arrived, feeds the causal run (:class:`pfnav.pipeline.causal.
CausalRun`: the start from the first seconds, then the 3-D kernel block by block) and sends
each new output as NMEA (GGA, RMC, GST: :func:`pfnav.io.nmea.nmea_epoch`) to every client of
``--nmea-out`` and as a JSON line to stdout. When the streams end (or on Ctrl-C) the run's
files are written as ``pfnav run`` writes them.

The latency of an output is the time from the arrival of the IMU sample it is the output
of (the bytes read, or the replay's emission) to its sentences sent: its median and 99th
percentile go into the summary (``live.latency_ms``), over the outputs after the start (the
start's first block holds the seconds it decided from). A stream that goes silent is said
on stderr once (the IMU: no solution until it resumes; the GNSS: the filter coasts on the
IMU, GGA quality 6), as is a run that falls behind real time (its newest output's sample
arrived more than :data:`BEHIND_S` ago)."""

from __future__ import annotations

import json
import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pfnav.config import PfnavConfig
from pfnav.io.records import GnssFixes
from pfnav.io.tables import InputError
from pfnav.io.ubx import EsfStream
from pfnav.live.server import NmeaServer
from pfnav.live.streams import (
    Connection,
    ImuLineParser,
    ImuStreamParser,
    NmeaParser,
    StreamThread,
    UbxParser,
    parse_endpoint,
)
from pfnav.pipeline.causal import CausalRun, new_run, read_records, read_truth, run_causal
from pfnav.pipeline.types import RunRequest, Solution

BEHIND_S = 1.0  # s: an output this late after its sample's arrival is behind real time
IMU_SILENT_S = 0.5  # s without an IMU sample: said on stderr
GNSS_SILENT_S = 3.0  # s without a fix: said on stderr (the filter coasts meanwhile)


@dataclass
class LiveOptions:
    """``pfnav live``'s own options: the inputs (``tcp://``, ``serial://`` or a file), a
    file's replay speed (0: as fast as it is read, 1: its own pace), the NMEA server's
    address, JSON lines on stdout, the start's window [s], whether the IMU waits for the
    GNSS stream (``sync``), and how long a dropped stream is waited for [s]."""

    imu: str
    gnss: str
    speed: float = 0.0
    nmea_out: str | None = None
    json_lines: bool = False
    start_window_s: float = 60.0
    sync: bool = False
    reconnect_s: float = 10.0


class FileReplay(threading.Thread):
    """A log's files as a stream: the IMU samples and the fixes in the order of their
    times (a fix before the samples after it), at ``speed`` × their own pace (0: as fast
    as the queue takes them), into ``q`` as :class:`~pfnav.live.streams.StreamThread` puts
    them. Either may be None (that input is a stream of its own)."""

    CHUNK = 20  # samples a put at speed 0

    def __init__(self, imu, fixes: GnssFixes | None, q: queue.Queue, speed: float) -> None:
        super().__init__(daemon=True, name="pfnav-live-replay")
        self.imu, self.fixes, self.q, self.speed = imu, fixes, q, speed
        self.stop = threading.Event()

    def _fix_rows(self, a: int, b: int) -> GnssFixes:
        m = np.zeros(len(self.fixes), bool)
        m[a:b] = True
        return self.fixes.select(m)

    def run(self) -> None:
        imu, fx = self.imu, self.fixes
        n_imu = 0 if imu is None else imu.t.size
        tf = np.empty(0) if fx is None else fx.t
        t_all = np.concatenate([imu.t[:1] if n_imu else [], tf[:1]])
        t_first = float(t_all.min()) if t_all.size else 0.0
        wall0 = time.perf_counter()
        i = j = 0
        try:
            while (i < n_imu or j < tf.size) and not self.stop.is_set():
                if self.speed > 0:
                    t_next = min(
                        imu.t[i] if i < n_imu else math.inf, tf[j] if j < tf.size else math.inf
                    )
                    wait = wall0 + (t_next - t_first) / self.speed - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                    now_t = t_first + (time.perf_counter() - wall0) * self.speed
                    b = int(np.searchsorted(imu.t, now_t, side="right")) if n_imu else 0
                    b = max(b, i + 1) if i < n_imu and imu.t[i] <= now_t else max(b, i)
                else:
                    b = min(i + self.CHUNK, n_imu)
                t_upto = imu.t[b - 1] if b > i else (tf[j] if j < tf.size else math.inf)
                jj = int(np.searchsorted(tf, t_upto, side="right")) if b > i else j + 1
                jj = min(max(jj, j), tf.size)
                now = time.perf_counter_ns()
                if jj > j:  # the fixes up to the chunk's last sample go first
                    self.q.put(("fixes", self._fix_rows(j, jj), now))
                    j = jj
                if b > i:
                    self.q.put(("imu", (imu.t[i:b], imu.f_m_s2[i:b], imu.w_rad_s[i:b]), now))
                    i = b
        finally:
            now = time.perf_counter_ns()
            if imu is not None:
                self.q.put(("imu-end", None, now))
            if fx is not None:
                self.q.put(("gnss-end", None, now))


class _Monitor:
    """Silences and lateness, each said once on stderr when it begins and when it ends."""

    def __init__(self, warn: Callable[[str], None]) -> None:
        self.warn = warn
        self.state: dict[str, bool] = {}
        self.said: list[str] = []

    def set(self, key: str, on: bool, begin: str, end: str) -> None:
        if on != self.state.get(key, False):
            self.state[key] = on
            text = begin if on else end
            if text:
                self.warn(text)
                self.said.append(text)


def run_live(
    cfg: PfnavConfig,
    req: RunRequest,
    opts: LiveOptions,
    emit: Callable[[str], None] | None = None,
    warn: Callable[[str], None] | None = None,
) -> Solution:
    """Fuse the streams of ``opts`` until they end (or Ctrl-C) and return the run's
    solution (its summary with the ``live`` section); ``emit`` takes each JSON line
    (``--json``), ``warn`` each line for stderr."""
    warn = warn or (lambda s: print(f"pfnav live: {s}", file=sys.stderr, flush=True))
    ep_imu, ep_gnss = parse_endpoint(opts.imu), parse_endpoint(opts.gnss)
    q: queue.Queue = queue.Queue()
    threads: list = []
    imu_file = fx_file = None
    time_info: dict = {"source": "stream"}
    if ep_imu.kind == "file" or ep_gnss.kind == "file":
        # a file is read by the run's own readers and replayed
        file_req = RunRequest(
            ep_imu.path if ep_imu.kind == "file" else req.imu,
            ep_gnss.path if ep_gnss.kind == "file" else req.gnss,
            live_start=opts.start_window_s,
        )
        if ep_imu.kind == "file" and ep_gnss.kind == "file":
            imu_file, time_info, fx_file = read_records(cfg, file_req)
        elif ep_imu.kind == "file":
            from pfnav.io.imu_logs import read_imu_log

            imu_file, time_info = read_imu_log(ep_imu.path, cfg.imu, opts.start_window_s)
        else:
            from pfnav.io.fixes import read_fixes

            fx_file = read_fixes(ep_gnss.path, cfg.gnss.format)
    if ep_imu.kind != "file" and cfg.imu.format not in ("auto", "generic-csv", "ubx-esf"):
        raise InputError(
            f"--imu {opts.imu}: a streamed IMU is read as pfnav's generic CSV lines or as a "
            f"u-blox receiver's ESF messages (ubx-esf), not {cfg.imu.format}"
        )
    # the receiver's own IMU in its one stream: --imu and --gnss name the same port
    shared = ep_imu.kind != "file" and str(ep_imu) == str(ep_gnss)
    if shared and cfg.gnss.format == "nmea":
        raise InputError(f"--imu {opts.imu}: an NMEA stream carries no IMU samples")
    sources = (str(ep_imu), str(ep_gnss))
    req = RunRequest(ep_imu.path or req.imu, ep_gnss.path or req.gnss, req.truth, "strapdown",
                     req.method, req.outages, live_start=opts.start_window_s)  # fmt: skip
    if imu_file is not None:
        run = new_run(cfg, req, imu_file, time_info, sync=opts.sync)
        run.sources = sources
    else:
        run = CausalRun(cfg, req, opts.start_window_s, opts.sync, sources, time_info)
    if fx_file is not None:
        run.fix_read += fx_file.rows_read - len(fx_file)
        for why, n in fx_file.skipped.items():
            run.fix_skipped[why] = run.fix_skipped.get(why, 0) + n
    streams: dict[str, StreamThread] = {}
    if imu_file is not None or fx_file is not None:
        threads.append(FileReplay(imu_file, fx_file, q, opts.speed))
    window = opts.start_window_s  # the start's seconds, and a UBX IMU's time base's
    if shared:
        esf = EsfStream(sources[0], window, cfg.imu.time_offset_s)
        streams["imu+gnss"] = StreamThread(
            "imu+gnss", Connection(ep_imu, opts.reconnect_s), UbxParser(sources[1], esf), q,
            ends=("imu", "gnss"),
        )  # fmt: skip
    elif ep_imu.kind != "file":
        if cfg.imu.format == "generic-csv":
            imu_parser = ImuLineParser(cfg.imu)
        elif cfg.imu.format == "ubx-esf":
            esf = EsfStream(sources[0], window, cfg.imu.time_offset_s)
            imu_parser = UbxParser(sources[0], esf, fixes=False)
        else:  # auto: from the stream's first bytes
            imu_parser = ImuStreamParser(cfg.imu, sources[0], window)
        streams["imu"] = StreamThread("imu", Connection(ep_imu, opts.reconnect_s), imu_parser, q)
    if ep_gnss.kind != "file" and not shared:
        # a u-blox's UBX (NAV-PVT), or with [gnss] format = "nmea" its NMEA sentences
        # (an NMEA stream without RMC is dated by the IMU's first sample, as a file is)
        parser = (
            NmeaParser(sources[1], lambda: float(run.imu_t.view[0]) if run.imu_t.n else None)
            if cfg.gnss.format == "nmea"
            else UbxParser(sources[1])
        )
        streams["gnss"] = StreamThread("gnss", Connection(ep_gnss, opts.reconnect_s), parser, q)
    threads += list(streams.values())
    server = None
    if opts.nmea_out is not None:
        ep = parse_endpoint(opts.nmea_out)
        if ep.kind != "tcp":
            raise InputError(f"--nmea-out {opts.nmea_out}: pfnav serves NMEA on tcp://HOST:PORT")
        server = NmeaServer(ep.host, ep.port, say=warn)
        warn(f"serving NMEA on tcp://{ep.host}:{server.port}")
    mon = _Monitor(warn)
    # a receiver's ESF IMU is held until its time base is fitted (the first --start-window
    # seconds of epochs): no sample until then is no silence
    esf_imu = shared or (cfg.imu.format in ("ubx-esf", "auto") and "imu" in streams)
    imu_heard = False
    # a stream, or a file at its own pace: silences and lateness mean something
    paced = bool(streams) or opts.speed > 0
    arrival = np.empty(1 << 16, np.int64)
    latency: list[np.ndarray] = []
    ended: set[str] = set()
    last_imu = last_fix = time.perf_counter_ns()  # the last arrivals [ns]
    emitted = 0
    caught_ns, catch_up_s = 0, None
    interrupted = False
    tic = time.perf_counter()
    # Ctrl-C ends the loop between blocks (an interrupt raised inside the compiled kernel
    # would leave it mid-sample): the run's files are then written as at a stream's end
    stop = threading.Event()
    old_handler = None
    if threading.current_thread() is threading.main_thread():
        old_handler = signal.signal(signal.SIGINT, lambda *_: stop.set())
    for th in threads:
        th.start()
    try:
        # until the IMU has ended (without it no solution; the GNSS may end first: coasting)
        # and, with --sync, the GNSS has passed its last sample too (or ended, or stayed
        # silent as long as a dropped stream is waited for)
        imu_end_at = None
        while not stop.is_set():
            if "imu" in ended:
                imu_end_at = imu_end_at or time.perf_counter()
                # no fix since the IMU ended for as long as a drop is waited for (a receiver
                # that talks without fixing does not hold the run up)
                heard = max(imu_end_at, last_fix / 1e9)
                waited = time.perf_counter() - heard > opts.reconnect_s
                passed = run.imu_t.n == 0 or run.gnss_time >= run.imu_t.view[-1] + run.tau
                if not opts.sync or "gnss" in ended or passed or waited:
                    break
            try:
                items = [q.get(timeout=0.05)]
            except queue.Empty:
                items = []
            while True:
                try:
                    items.append(q.get_nowait())
                except queue.Empty:
                    break
            for kind, payload, t_ns in items:
                if kind == "imu":
                    imu_heard = True
                    n0 = run.imu_t.n
                    run.add_imu(*payload)
                    if run.imu_t.n > arrival.size:
                        arrival = np.concatenate([arrival, np.empty_like(arrival)])
                    arrival[n0 : run.imu_t.n] = t_ns
                    last_imu = t_ns
                elif kind == "fixes":
                    run.add_fixes(payload)
                    last_fix = t_ns
                elif kind == "imu-time":  # a UBX IMU's time base, fitted before its samples
                    run.time_info.update(payload)
                elif kind in ("error", "info"):
                    warn(payload)
                    mon.said.append(payload)
                elif kind.endswith("-end"):
                    ended.add(kind[:-4])
                    if kind == "gnss-end":
                        run.end_gnss()
            was_started = run.s is not None
            n_gaps = len(run.imu_gaps)
            res = run.advance()
            for g in run.imu_gaps[n_gaps:]:
                text = (f"the IMU resumed after {g:.2f} s, beyond [imu] max_gap_s = "
                        f"{cfg.imu.max_gap_s:g} s: the filter bridged it as one step")  # fmt: skip
                warn(text)
                mon.said.append(text)
            if res is not None and res[0].size:
                emitted += res[0].size
                sent = _send(run, res, server, emit)
                late = sent - arrival[res[0]]
                if not was_started:
                    # the start's block: the seconds it decided from, filtered at once; what
                    # arrived meanwhile waited for it (the catch-up, said apart)
                    caught_ns, catch_up_s = int(sent[-1]), (sent[-1] - arrival[res[0][-1]]) / 1e9
                else:
                    latency.append(late[arrival[res[0]] > caught_ns])
                mon.set("behind", bool(late[-1] > BEHIND_S * 1e9) and was_started and paced,
                        f"falling behind real time: output {late[-1] / 1e9:.2f} s after its "
                        "sample arrived", "back in real time")  # fmt: skip
            now = time.perf_counter_ns()
            if not paced:  # a file read as fast as it can be: no pace to keep or miss
                continue
            if "imu" not in ended and (imu_heard or not esf_imu):
                mon.set("imu", now - last_imu > IMU_SILENT_S * 1e9,
                        f"the IMU is silent ({IMU_SILENT_S:g} s without a sample): no "
                        "solution until it resumes", "the IMU is back")  # fmt: skip
            if "gnss" not in ended and run.s is not None:
                mon.set("gnss", now - last_fix > GNSS_SILENT_S * 1e9,
                        f"the GNSS is silent ({GNSS_SILENT_S:g} s without a fix): the filter "
                        "coasts on the IMU (GGA quality 6)", "the GNSS is back")  # fmt: skip
        # what is left: nothing more will come, so every sample is filtered now and sent
        run.end_gnss()
        res = run.advance()
        if res is not None and res[0].size:
            emitted += res[0].size
            _send(run, res, server, emit)
    finally:
        for th in threads:
            th.stop.set()
        for th in threads:
            th.join(timeout=2.0)  # their counts, complete
        if server is not None:
            server.close()
        if old_handler is not None:
            # a second Ctrl-C while the files are written is said, not a traceback
            signal.signal(signal.SIGINT, lambda *_: warn("writing the run's files: a moment"))
    if stop.is_set():
        interrupted = True
        warn("stopped (Ctrl-C): writing the run's files")
    wall = time.perf_counter() - tic
    if run.imu_t.n == 0:
        why = next((x for x in mon.said if x.startswith(f"{sources[0]}: could not")), None)
        raise InputError(why or f"--imu {opts.imu}: no IMU sample arrived")
    truth = read_truth(req, float(run.imu_t.view[0])) if req.truth else None
    sol = run_causal(cfg, run, req, truth)
    lat = np.concatenate(latency) / 1e6 if latency else np.empty(0)
    span = float(run.imu_t.view[-1] - run.imu_t.view[0])
    dt_imu = span / max(run.imu_t.n - 1, 1)
    sol.summary["live"] = {
        "inputs": {"imu": sources[0], "gnss": sources[1]},
        "speed": opts.speed if imu_file is not None or fx_file is not None else None,
        "sync": opts.sync,
        "outputs": emitted,
        "latency_ms": _latency(lat),
        "start_catch_up_s": catch_up_s,
        # the filter's own time per IMU sample against the IMU's period: how much faster
        # than real time it runs (the margin a slower machine or more navigators has)
        "filter_s_per_sample": run.runtime_s / max(run.k_t.n - run.s.k0, 1),
        "real_time_margin": dt_imu * max(run.k_t.n - run.s.k0, 1) / max(run.runtime_s, 1e-9),
        "imu_period_s": dt_imu,
        "wall_s": wall,
        "interrupted": interrupted,
        "streams": {k: th.counts() for k, th in streams.items()},
        "nmea_epochs_sent": 0 if server is None else server.sent,
        "imu_gaps_s": run.imu_gaps,
        "said": mon.said,
    }
    return sol


def _latency(lat_ms: np.ndarray) -> dict:
    if lat_ms.size == 0:
        return {"outputs": 0}
    return {
        "outputs": int(lat_ms.size),
        "median": float(np.median(lat_ms)),
        "p99": float(np.percentile(lat_ms, 99)),
        "max": float(lat_ms.max()),
    }


def _send(run: CausalRun, res: tuple, server: NmeaServer | None, emit) -> np.ndarray:
    """The block's outputs as NMEA to the server's clients and JSON lines to ``emit``;
    returns when each was sent [ns, perf_counter]."""
    from pfnav.io.nmea import nmea_epoch

    idx, llh, vel, rpy, std, cov_ne = res[0], res[1], res[2], res[3], res[6], res[10]
    t_run = run.k_t.view[idx]
    tf = run.kept_t.view  # the fixes the filter takes, in time order
    jf = np.searchsorted(tf, t_run, side="right") - 1
    coast = (jf < 0) | (t_run - tf[np.maximum(jf, 0)] > max(1.0, 2.5 * run.dt_fix))
    sent = np.empty(idx.size, np.int64)
    for i in range(idx.size):
        t_gpst = float(t_run[i] + run.t0)
        lat, lon = math.degrees(llh[i, 0]), math.degrees(llh[i, 1])
        if server is not None:
            server.send(nmea_epoch(t_gpst, lat, lon, float(llh[i, 2]), vel[i], std[i, :3],
                                   float(cov_ne[i]), 0, bool(coast[i])))  # fmt: skip
        if emit is not None:
            emit(json.dumps({
                "t_gpst": round(t_gpst, 4), "lat_deg": lat, "lon_deg": lon,
                "h_m": float(llh[i, 2]), "vel_ned_mps": [float(v) for v in vel[i]],
                "rpy_deg": [math.degrees(float(a)) for a in rpy[i]],
                "std_ned_m": [float(s) for s in std[i, :3]], "coasting": bool(coast[i]),
            }))  # fmt: skip
        sent[i] = time.perf_counter_ns()
    return sent
