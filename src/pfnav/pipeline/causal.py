"""The causal 3-D run: a stream's start decided from its first seconds, then the filter
block by block as the samples arrive (``pfnav live``; ``pfnav run --live-start T`` runs the
same on a log's files, which is how a live solution is checked against a file's).

A run over a whole log decides what the log implies from all of it: the IMU's clock, the
mount, the fixes' velocity lag, the platform, the noise densities, the slow GNSS error, the
walker's sway, and the standstill mask (a window centred on each sample). A stream has only
its past. :class:`CausalRun` therefore

- takes the samples as they come, skipping and counting what the read stage would refuse
  (a sample out of time order or repeated, a value not finite or beyond any MEMS sensor's
  range; a fix likewise, and a fix that only a speed beyond ``[gnss] max_speed_mps`` reaches
  from both the fix before and the last one taken — the read stage's spike test, which
  looks one fix ahead, decided from the past);
- once the IMU covers ``window_s`` seconds, starts exactly as ``pfnav run`` does, on those
  seconds as if they were the whole log (the read stage's clock, velocity lag and platform,
  the mount, :func:`pfnav.pipeline.start_strapdown.start_ins`); a start those seconds cannot
  make (no fix at walking speed yet, say) is tried again every :data:`START_RETRY_S`
  seconds of data;
- from then on applies the start's decisions to every later sample and fix as it arrives:
  the clock shift, the axis map and mount, the fixes' white σ (:func:`~pfnav.pipeline.
  start_strapdown.fix_sigmas` with the start's settings) and the outage windows; the
  standstill mask from a window that *ends* at each sample (:func:`pfnav.nav.frames.
  trailing_static`) and the fix before it;
- and advances the 3-D kernel (:func:`pfnav.pipeline.filtering.kernel_block`) over what is
  filterable: every sample received, or with ``sync`` only those the GNSS stream has
  passed (a fix is then taken at the sample after its time whatever order the two streams
  arrived in, as a file's run takes it; without ``sync`` a fix that arrives late is taken
  with its age at the next sample, up to :data:`MAX_FIX_AGE_S`, and an older one is
  skipped as late).

Every step is a function of each sample and the ones before it, so the solution does not
depend on how the samples were cut into blocks: fed the same samples in the same order, a
stream's solution equals ``run --live-start``'s bit for bit (``tests/test_live.py``). It
differs from a plain ``run`` by what the first seconds decide differently from the whole log
(docs/results.rst and the CHANGELOG give the figures). Not yet causal: ``--smooth`` (a
smoother needs the end), ``--gnss-degrade`` (its noise is drawn over the whole log), tight coupling.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pfnav.config import PfnavConfig
from pfnav.evaluate.outages import Outage, apply_outages
from pfnav.filters.ins import (
    COUNT_NONFINITE,
    kernel_carry,
    line_records,
    raw_records,
    smoother_records,
)
from pfnav.filters.particle import FilterDegeneracyError
from pfnav.io.records import GnssFixes, ImuSamples
from pfnav.io.tables import InputError
from pfnav.io.validate import (
    FIX_SKIP_REASONS,
    MAX_ACC_M_S2,
    MAX_GYRO_RAD_S,
    screen_fixes,
    validate_imu,
)
from pfnav.nav.frames import axis_map, rotation_rpy, trailing_static
from pfnav.pipeline.clock import filter_clock
from pfnav.pipeline.filtering import ins_solution, kernel_block, navigator_extras
from pfnav.pipeline.read import log_from_records, usable_fixes
from pfnav.pipeline.start_strapdown import (
    fix_sigmas,
    fixes_ned,
    flat_vertical_velocity,
    sensor_frames,
    start_ins,
    strapdown_method,
)
from pfnav.pipeline.types import Fixes3D, Log, RunRequest, Solution

START_RETRY_S = 5.0  # a start the first seconds cannot make is tried again this much later
MAX_FIX_AGE_S = 0.25  # s: the oldest fix the kernel's buffer of velocity increments reaches


class _Rows:
    """A growing array of rows (amortised doubling): the views the kernel reads stay
    contiguous, and appending a block never copies the rows before it more than log₂ times."""

    def __init__(self, tail: tuple[int, ...] = (), dtype=float) -> None:
        self.a = np.empty((1024, *tail), dtype)
        self.n = 0

    def extend(self, rows: np.ndarray) -> None:
        m = rows.shape[0]
        if self.n + m > self.a.shape[0]:
            grown = np.empty(
                (max(2 * self.a.shape[0], self.n + m), *self.a.shape[1:]), self.a.dtype
            )
            grown[: self.n] = self.a[: self.n]
            self.a = grown
        self.a[self.n : self.n + m] = rows
        self.n += m

    @property
    def view(self) -> np.ndarray:
        return self.a[: self.n]


def _skip(counts: dict, why: str, n: int = 1) -> None:
    if n:
        counts[why] = counts.get(why, 0) + int(n)


def clipped_outages(outages: list[Outage], t_first: float, t_end: float) -> list[Outage]:
    """The windows as the first seconds (up to ``t_end``, the windows counted from
    ``t_first``; both on one clock [s]) see them: those begun, cut at ``t_end``."""
    out = []
    for o in outages:
        a, b = o.window(t_first)
        if a < t_end:
            out.append(Outage(o.start_s, min(b, t_end) - a, o.satellites))
    return out


class CausalRun:
    """A 3-D run fed as it goes (see the module notes): :meth:`add_imu` and :meth:`add_fixes`
    take the samples, :meth:`advance` filters what can be filtered and returns the new
    outputs, :meth:`finish` the run's :class:`~pfnav.pipeline.types.Solution`.

    Parameters
    ----------
    cfg, req
        The configuration and the request (method, particles, seed, outages, truth), as
        ``pfnav run`` takes them.
    window_s
        The IMU seconds the start decides from [s].
    sync
        Filter a sample only once the GNSS stream has passed its time (or ended).
    sources
        The names of the IMU's and the GNSS's inputs, for messages and the summary.
    time_info
        The IMU's time base as its reader found it (the summary's ``imu_time_base``).
    """

    def __init__(
        self,
        cfg: PfnavConfig,
        req: RunRequest,
        window_s: float = 60.0,
        sync: bool = False,
        sources: tuple[str, str] = ("imu", "gnss"),
        time_info: dict | None = None,
    ) -> None:
        if req.coupling == "tight":
            raise InputError("a causal run (live, --live-start) takes fixes: --coupling loose")
        if req.degrade is not None:
            raise InputError("--gnss-degrade draws its noise over the whole log: not causal")
        if req.smooth:
            raise InputError("--smooth needs the log's end: not causal (smooth the run's files)")
        if req.span is not None and any(v is not None for v in req.span):
            raise InputError("--from/--to cut a log's files: not with a causal run (cut them)")
        if any(o.satellites > 0 for o in req.outages):
            raise InputError("partial outages (START:LENGTH:K) need raw measurements: not causal")
        if not (window_s > 0 and math.isfinite(window_s)):
            raise InputError(f"--live-start {window_s:g}: the start's window must be > 0 s")
        # the filter chosen once (--filter, else [filter] method, else the EKF): the summary's
        method, self.method_why = strapdown_method(cfg, req)
        req = replace(req, method=method)
        self.cfg, self.req, self.window_s, self.sync = cfg, req, float(window_s), sync
        self.sources = sources
        self.time_info = dict(time_info or {})
        # the samples taken, raw (GPST, the sensor's axes, SI), and what was skipped
        self.imu_t, self.imu_f, self.imu_w = _Rows(), _Rows((3,)), _Rows((3,))
        self.imu_read = 0
        self.imu_skipped: dict[str, int] = {}
        self.fx: dict[str, _Rows] = {
            "t": _Rows(),
            "lat": _Rows(),
            "lon": _Rows(),
            "h": _Rows(),
            "q": _Rows(),
            "std": _Rows((3,)),
            "vel": _Rows((3,)),
            "vstd": _Rows((3,)),
            "ns": _Rows(),
        }
        self.fix_read = 0
        self.fix_skipped: dict[str, int] = {}
        self.has_vel: bool | None = None
        # the fix screen's state (pfnav.io.validate.screen_fixes): the newest GPST received,
        # (t, north, east) of the last fix taken and of the last received (t NaN: none)
        self._screen = np.array([-math.inf] + [math.nan] * 6)
        self.gnss_ended = False
        # after the start
        self.s = None
        self.tau = 0.0  # the IMU clock's shift the start found [s]
        self.tries = 0
        self.why_not = "the IMU has not covered the start's window yet"
        self.out: list[_Rows] | None = None  # the kernel's outputs, grown block by block
        self.imu_gaps: list[float] = []  # s: silences beyond [imu] max_gap_s after the start
        self.k_done = 0
        self.runtime_s = 0.0  # the filter's seconds, its kernels' compilation apart
        self.compile_s = 0.0

    # --- intake -----------------------------------------------------------------------
    def add_imu(self, t: np.ndarray, f: np.ndarray, w: np.ndarray) -> int:
        """IMU samples in GPST [s] (the config's offset applied), specific force [m/s²] and
        angular rate [rad/s] on the sensor's axes; returns how many were taken."""
        t, f, w = np.asarray(t, float), np.asarray(f, float), np.asarray(w, float)
        self.imu_read += t.size
        ok = np.isfinite(t) & np.isfinite(f).all(axis=1) & np.isfinite(w).all(axis=1)
        _skip(self.imu_skipped, "nonfinite_value", (~ok).sum())
        rng = (np.abs(f) <= MAX_ACC_M_S2).all(axis=1) & (np.abs(w) <= MAX_GYRO_RAD_S).all(axis=1)
        _skip(self.imu_skipped, "out_of_range", (ok & ~rng).sum())
        ok &= rng
        # in time order after the last sample taken (a stream cannot be re-sorted)
        last = self.imu_t.view[-1] if self.imu_t.n else -math.inf
        # a sample is taken when it is later than every one before it (those taken are
        # increasing, so the running maximum is the last taken): no loop over samples
        idx = np.flatnonzero(ok)
        tk = t[idx]
        before = np.maximum.accumulate(np.concatenate([[last], tk]))[:-1]
        later = tk > before
        _skip(self.imu_skipped, "repeated_time", (tk == before).sum())
        _skip(self.imu_skipped, "time_backwards", (tk < before).sum())
        keep = np.zeros(t.size, bool)
        keep[idx[later]] = True
        self.imu_t.extend(t[keep])
        self.imu_f.extend(f[keep])
        self.imu_w.extend(w[keep])
        return int(keep.sum())

    def add_fixes(self, fx: GnssFixes) -> int:
        """GNSS fixes (GPST) as a reader or a stream's parser made them; returns how many
        were taken. The checks of :func:`pfnav.io.validate.validate_fixes`, one fix at a
        time, and the quality filter."""
        n = len(fx)
        self.fix_read += n
        if n == 0:
            return 0
        if self.has_vel is None:
            self.has_vel = fx.vel_enu_mps is not None
        nan3 = np.full((n, 3), np.nan)
        std = fx.std_enu_m if fx.std_enu_m is not None else nan3
        vel = fx.vel_enu_mps if fx.vel_enu_mps is not None else nan3
        vstd = fx.vel_std_enu_mps if fx.vel_std_enu_mps is not None else nan3
        ns = fx.n_sats if fx.n_sats is not None else np.full(n, np.nan)
        max_q, max_v = self.cfg.gnss.max_quality, self.cfg.gnss.max_speed_mps
        t = np.ascontiguousarray(fx.t, float)
        lat, lon = np.asarray(fx.lat_deg, float), np.asarray(fx.lon_deg, float)
        h = np.asarray(fx.h_m, float)
        # the per-fix checks over arrays, in their order (a fix gets the first it fails);
        # then the ones that depend on the fixes before it, one at a time (compiled)
        code = np.zeros(n, np.int64)
        for c, bad in (
            (4, self.has_vel & ~np.isfinite(vel).all(axis=1)),
            (3, (std < 0).any(axis=1) | (vstd < 0).any(axis=1)),
            (2, ~((np.abs(lat) <= 90.0) & (np.abs(lon) <= 360.0) & (-1.0e4 < h) & (h < 1.0e5))),
            (1, ~(np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h))),
        ):
            code[bad] = c
        screen_fixes(t, lat, lon, np.asarray(fx.quality, np.int64), code, int(max_q),
                     float(max_v), self._screen)  # fmt: skip
        for c in np.unique(code[code > 0]):
            why = FIX_SKIP_REASONS[c]
            _skip(self.fix_skipped, f"quality_worse_than_{max_q}" if why == "quality" else why,
                  int(np.sum(code == c)))  # fmt: skip
        taken = np.flatnonzero(code == 0)
        if taken.size:
            k = taken
            for key, a in (
                ("t", fx.t), ("lat", fx.lat_deg), ("lon", fx.lon_deg), ("h", fx.h_m),
                ("q", fx.quality), ("std", std), ("vel", vel), ("vstd", vstd), ("ns", ns),
            ):  # fmt: skip
                self.fx[key].extend(np.asarray(a, float)[k])
        return len(taken)

    @property
    def gnss_time(self) -> float:
        """GPST [s] of the newest fix received (-inf: none yet)."""
        return float(self._screen[0])

    def end_gnss(self) -> None:
        """The GNSS stream has ended: nothing more to wait for."""
        self.gnss_ended = True

    # --- the start ----------------------------------------------------------------------
    def _fixes_raw(self, upto: int | None = None) -> GnssFixes:
        v = {k: r.view[:upto] for k, r in self.fx.items()}
        fx = GnssFixes(
            v["t"].copy(), v["lat"].copy(), v["lon"].copy(), v["h"].copy(),
            v["q"].astype(np.int64), v["std"].copy(),
            v["vel"].copy() if self.has_vel else None,
            v["vstd"].copy() if self.has_vel else None,
            v["ns"].copy(), source=self.sources[1],
        )  # fmt: skip
        fx.rows_read = self.fix_read
        fx.skipped = dict(self.fix_skipped)
        return fx

    def _try_start(self, t_end: float) -> bool:
        """The start on the samples up to ``t_end`` (GPST), as ``pfnav run`` makes it on a
        log of only those; False (and why) where they cannot make one yet."""
        cfg = self.cfg
        n_imu = int(np.searchsorted(self.imu_t.view, t_end, side="right"))
        n_fix = int(np.searchsorted(self.fx["t"].view, t_end, side="right"))
        self.tries += 1
        imu = ImuSamples(
            self.imu_t.view[:n_imu].copy(),
            self.imu_f.view[:n_imu].copy(),
            self.imu_w.view[:n_imu].copy(),
            source=self.sources[0],
        )
        try:
            if n_fix < 2:
                raise InputError(f"{self.sources[1]}: fewer than two fixes yet")
            imu = validate_imu(imu, cfg.imu.max_gap_s)
            fixes_all, fixes, imu = usable_fixes(
                cfg, imu, self._fixes_raw(n_fix), None, self.sources[0], self.sources[1]
            )
            t_first = float(fixes.t[0])
            outages = clipped_outages(self.req.outages, t_first, t_end)
            t_raw0 = imu.t.copy()
            log = log_from_records(
                cfg, imu, fixes, fixes_all, dict(self.time_info), outages, None, t_first
            )
            tau = float(log.time_info["residual_offset"].get("applied_s", 0.0))
            _, _, _, fixes3d, info = sensor_frames(cfg, log)
            self.t0, self.tau, self.t_first = log.t0, tau, t_first
            roll, pitch, yaw = info["mount_rpy_deg"]
            self.a_frd = rotation_rpy(roll, pitch, yaw) @ axis_map(cfg.imu.axes)
            self.flat = flat_vertical_velocity(fixes)
            self.vel_lag = log.vel_lag_s
            # every sample and fix from here on through the start's decisions
            t, w, f = self._imu_frd(0, n_imu, t_raw0)
            fx3 = self._fixes3d(0, n_fix)
            speed, vel_sd = self._fix_speeds(fx3)
            dt = float(np.median(np.diff(t)))
            self.static_n = max(3, int(round(cfg.strapdown.static_window_s / dt)))
            keep = self._keep(fx3.t)
            tf_keep = fx3.t[keep]
            self.static_reach = (
                max(1.0, 2.0 * float(np.median(np.diff(tf_keep)))) if tf_keep.size > 1 else 1.0
            )
            static = self._static(t, w, f, 0, fx3.t, speed, vel_sd, keep)
            # the mount decided from these seconds is doubtful: its yaw's σ goes with it
            # (none where the config gives the mount)
            est = info.get("mount_estimate") or {}
            yaw_sd = float(est.get("sigma_yaw_deg") or 0.0)
            yaw_sd = yaw_sd if cfg.imu.mount_yaw_deg is None else 0.0
            s = start_ins(
                cfg, t, w, f, fx3, self.req.method, outages, static=static,
                t_first_fix=t_first - log.t0, mount_yaw_sigma_deg=yaw_sd,
            )  # fmt: skip
        except InputError as e:
            self.why_not = str(e)
            return False
        self.log, self.info = log, info
        self.start_info = {
            "window_s": self.window_s,
            "tries": self.tries,
            "t_end_s": t_end - log.t0,
        }
        # the kernel's arrays, grown as the samples come (the start's, for the first seconds)
        self.k_t, self.k_w, self.k_f, self.k_static = (
            _Rows(),
            _Rows((3,)),
            _Rows((3,)),
            _Rows((), bool),
        )
        for r, a in ((self.k_t, t), (self.k_w, w), (self.k_f, f), (self.k_static, static)):
            r.extend(a)
        self.k_fx = {
            "t": _Rows(), "llh": _Rows((3,)), "vel": _Rows((3,)), "std": _Rows((3,)),
            "vstd": _Rows((3,)), "wstd": _Rows((3,)), "keep": _Rows((), bool),
            "speed": _Rows(), "sd": _Rows(),
        }  # fmt: skip
        self.kept_t = _Rows()
        self._extend_fixes(fx3, s)
        # the fix interval the outputs' coasting is judged by (the first seconds')
        self.dt_fix = float(np.median(np.diff(tf_keep))) if tf_keep.size > 1 else 1.0
        self.n_imu_in, self.n_fix_in = n_imu, n_fix
        raw = raw_records(None)
        dt_imu = float(np.median(np.diff(t[s.k0 :]))) if t.size - s.k0 > 1 else dt
        self.raw = raw
        self.carry = kernel_carry(s.q.shape[0], s.k0, dt_imu, s.theta, raw)
        self.extras = navigator_extras(s)
        self.rec = smoother_records(0, s.p0.shape[1])
        self.lines = line_records(0, s.q.shape[0])
        self.counter = np.zeros(1, np.int64)
        self.k_done = s.k0
        self.s = s
        return True

    def _imu_frd(self, a: int, b: int, t_raw: np.ndarray | None = None) -> tuple:
        """IMU samples ``a:b`` on the run clock and in FRD, elementwise (the same digits
        whichever block a sample comes in)."""
        t = (self.imu_t.view[a:b] if t_raw is None else t_raw) + self.tau
        t = t - self.t0
        m = self.a_frd
        f, w = self.imu_f.view[a:b], self.imu_w.view[a:b]
        f_frd = np.empty_like(f)
        w_frd = np.empty_like(w)
        for i in range(3):
            f_frd[:, i] = m[i, 0] * f[:, 0] + m[i, 1] * f[:, 1] + m[i, 2] * f[:, 2]
            w_frd[:, i] = m[i, 0] * w[:, 0] + m[i, 1] * w[:, 1] + m[i, 2] * w[:, 2]
        return t, w_frd, f_frd

    def _fixes3d(self, a: int, b: int) -> Fixes3D:
        v = {k: r.view[a:b] for k, r in self.fx.items()}
        fx = GnssFixes(
            v["t"], v["lat"], v["lon"], v["h"], v["q"].astype(np.int64), v["std"],
            v["vel"] if self.has_vel else None, v["vstd"] if self.has_vel else None,
        )  # fmt: skip
        return replace(fixes_ned(fx, self.t0, self.flat), vel_lag_s=self.vel_lag)

    def _keep(self, t_run: np.ndarray) -> np.ndarray:
        """The fixes outside the outage windows (times on the run clock)."""
        keep = np.ones(t_run.size, bool)
        for o in self.req.outages:
            a, b = o.window(self.t_first - self.t0)
            keep &= ~((t_run >= a) & (t_run < b))
        return keep

    def _fix_speeds(self, fx3: Fixes3D) -> tuple[np.ndarray, np.ndarray]:
        """Each fix's horizontal speed [m/s] and its σ (the reported velocity's, as
        :func:`~pfnav.pipeline.start_strapdown.fix_velocities` takes them; NaN without one:
        a track's slope needs the fixes after it)."""
        speed = np.hypot(fx3.vel_ned[:, 0], fx3.vel_ned[:, 1])
        sd = np.hypot(fx3.vel_std_ned[:, 0], fx3.vel_std_ned[:, 1])
        sd = np.where(np.isfinite(sd), sd, math.sqrt(2.0) * self.cfg.strapdown.gnss_vel_sigma_mps)
        return speed, sd

    def _static(self, t, w, f, k_first: int, tf, speed, sd, keep) -> np.ndarray:
        """The standstill flags of the kernel's samples ``k_first …`` (their arrays ``t``
        [s, run clock], ``w``, ``f``): the IMU quiet over the window ending at each sample,
        and the last kept fix at or before it (times ``tf``, ``speed``, its σ ``sd``),
        within reach, not saying it moves — the start's rule (:func:`~pfnav.pipeline.
        start_strapdown.detect_static`) from the past."""
        c = self.cfg.strapdown
        lo = max(0, k_first - self.static_n + 1)  # the window reaches into the block before
        ww = np.concatenate([self.k_w.view[lo:k_first], w]) if k_first > lo else w
        ff = np.concatenate([self.k_f.view[lo:k_first], f]) if k_first > lo else f
        quiet = trailing_static(
            np.ascontiguousarray(ff), np.ascontiguousarray(ww), self.static_n,
            c.static_acc_std, math.radians(c.static_gyro_std_dps), k_first - lo,
        )  # fmt: skip
        ok = keep & np.isfinite(speed)
        tf, moving = tf[ok], (speed[ok] - 3.0 * np.nan_to_num(sd[ok])) > c.align_static_speed_mps
        if tf.size == 0:
            return quiet
        j = np.searchsorted(tf, t, side="right") - 1
        jj = np.maximum(j, 0)
        near = (j >= 0) & (t - tf[jj] <= self.static_reach)
        return quiet & ~(near & moving[jj])

    def _extend_fixes(self, fx3: Fixes3D, s) -> None:
        """The kernel's fix arrays grown by ``fx3`` (white σ from the start's settings)."""
        course = fx3.vel_ned[:, :2] if self.has_vel else np.full((fx3.t.size, 2), np.nan)
        speed, sd = self._fix_speeds(fx3)
        for key, a in (
            ("t", fx3.t), ("llh", fx3.llh), ("vel", fx3.vel_ned), ("std", fx3.std_ned),
            ("vstd", fx3.vel_std_ned), ("wstd", fix_sigmas(s.settings, fx3, s.fix_gm, course)),
            ("keep", self._keep(fx3.t)), ("speed", speed), ("sd", sd),
        ):  # fmt: skip
            self.k_fx[key].extend(a)
        self.kept_t.extend(fx3.t[self._keep(fx3.t)])  # the fixes the filter takes [s, run]

    def _views(self) -> None:
        """The start's arrays as views of everything taken so far (no copy)."""
        s, v = self.s, {k: r.view for k, r in self.k_fx.items()}
        s.t, s.w_frd, s.f_frd, s.static = (
            self.k_t.view,
            self.k_w.view,
            self.k_f.view,
            self.k_static.view,
        )
        s.fixes = Fixes3D(v["t"], v["llh"], v["vel"], v["std"], v["vstd"], self.vel_lag)
        s.fix_std_ned, s.keep = v["wstd"], v["keep"]

    # --- the filter ---------------------------------------------------------------------
    def _check_gaps(self, a: int, b: int) -> None:
        """The IMU's silences beyond ``[imu] max_gap_s`` among the samples ``a:b`` about to be
        filtered (and the one before them): counted and said; the kernel bridges them as one
        long step (a run over a file refuses such a log)."""
        t = self.imu_t.view[max(a - 1, 0) : b]
        dt = np.diff(t)
        for g in dt[dt > self.cfg.imu.max_gap_s]:
            self.imu_gaps.append(float(g))

    def _drop_before_gap(self) -> None:
        """Before the start: a silence beyond ``[imu] max_gap_s`` begins the stream again
        after it (the samples and fixes before it are skipped and counted), as a log cut
        there would."""
        t = self.imu_t.view
        if t.size < 2:
            return
        big = np.flatnonzero(np.diff(t) > self.cfg.imu.max_gap_s)
        if big.size == 0:
            return
        k = int(big[-1]) + 1  # the first sample after the last gap
        _skip(self.imu_skipped, "before_a_gap", k)
        for r in (self.imu_t, self.imu_f, self.imu_w):
            tail = r.view[k:].copy()
            r.n = 0
            r.extend(tail)
        m = int(np.searchsorted(self.fx["t"].view, t_new0 := float(self.imu_t.view[0])))
        if m:
            _skip(self.fix_skipped, "before_a_gap", m)
            for r in self.fx.values():
                tail = r.view[m:].copy()
                r.n = 0
                r.extend(tail)
        self.tries = 0
        self.why_not = f"the IMU was silent for longer than [imu] max_gap_s before {t_new0:.3f}"

    def _start_due(self) -> float | None:
        """The GPST to start at when the samples (and with ``sync`` the fixes) have reached
        it, else None."""
        self._drop_before_gap()
        if self.imu_t.n == 0:
            return None
        t_end = float(self.imu_t.view[0]) + self.window_s + START_RETRY_S * self.tries
        if self.imu_t.view[-1] < t_end:
            return None
        if self.sync and not self.gnss_ended and self.gnss_time < t_end:
            return None
        return t_end

    def advance(self) -> tuple | None:
        """Filter what can be filtered now (starting first where the samples allow it);
        returns the kernel's outputs of the new samples (:func:`~pfnav.pipeline.filtering.
        kernel_block`), or None."""
        while self.s is None:
            t_end = self._start_due()
            if t_end is None or self._try_start(t_end):
                break
        if self.s is None:
            return None
        s = self.s
        n_fix = self.fx["t"].n
        if n_fix > self.n_fix_in:
            fx3 = self._fixes3d(self.n_fix_in, n_fix)
            self.n_fix_in = n_fix
            done_t = self.k_t.view[self.k_done - 1] if self.k_done > 0 else -math.inf
            late = fx3.t < done_t - MAX_FIX_AGE_S
            if late.any():  # older than the kernel's buffer reaches back: skipped, counted
                _skip(self.fix_skipped, "late", late.sum())
                fx3 = Fixes3D(
                    *(
                        a[~late]
                        for a in (fx3.t, fx3.llh, fx3.vel_ned, fx3.std_ned, fx3.vel_std_ned)
                    ),
                    self.vel_lag,
                )  # noqa: E501
            self._extend_fixes(fx3, s)
        n = self.imu_t.n
        if self.sync and not self.gnss_ended:
            # the samples the GNSS stream has passed, on its clock (the IMU's shifted)
            n = int(np.searchsorted(self.imu_t.view, self.gnss_time - self.tau, side="right"))
        if n > self.k_t.n:
            self._check_gaps(self.k_t.n, n)
            k_first = self.k_t.n
            t, w, f = self._imu_frd(k_first, n)
            v = self.k_fx
            static = self._static(
                t, w, f, k_first, v["t"].view, v["speed"].view, v["sd"].view, v["keep"].view
            )
            for r, a in ((self.k_t, t), (self.k_w, w), (self.k_f, f), (self.k_static, static)):
                r.extend(a)
        k_to = self.k_t.n
        if k_to <= self.k_done or (self.k_done > s.k0 and k_to == self.k_done):
            return None
        self._views()
        with filter_clock() as clock:  # a first block compiles the kernel: said apart
            res = kernel_block(
                s, self.rec, self.lines, self.raw, self.counter, self.carry, self.extras, k_to, -1
            )
        self.runtime_s += clock["runtime_s"]
        self.compile_s += clock["compile_s"]
        self.k_done = k_to
        if self.carry[13][COUNT_NONFINITE] >= 0:
            k_bad = int(self.carry[13][COUNT_NONFINITE])
            raise FilterDegeneracyError(
                f"the navigator's state turned non-finite at t = {s.t[k_bad]:.3f} s (IMU "
                f"sample {k_bad}): the IMU's samples there cannot be navigated"
            )
        if res[0].size:
            if self.out is None:
                self.out = [_Rows(a.shape[1:], a.dtype) for a in res]
            for i, (r, a) in enumerate(zip(self.out, res, strict=True)):
                if i != 8:  # the counts: the carry's, cumulative
                    r.extend(a)
        return res

    def finish(self, truth=None) -> tuple:
        """Filter the rest and join the blocks: ``(InsSolution, log, frames' info)`` for
        :func:`pfnav.pipeline.solution.strapdown_solution`; ``truth`` (GnssFixes) scores it."""
        self.end_gnss()
        self.advance()
        if self.s is None:
            span = self.imu_t.view[-1] - self.imu_t.view[0] if self.imu_t.n > 1 else 0.0
            raise InputError(
                f"{self.sources[0]}: no start in the stream's {span:.1f} s (the start's window "
                f"{self.window_s:g} s): {self.why_not}"
            )
        s = self.s
        self._views()
        # the windows must lie inside the data, as a run's must (one line if not)
        apply_outages(s.fixes.t, self.req.outages, float(s.t[-1]), self.t_first - self.t0)
        joined = tuple(self.carry[13] if i == 8 else r.view for i, r in enumerate(self.out))
        ins = ins_solution(s, joined)
        ins.info["live_start"] = self.start_info | {"sync": self.sync}
        counts = {
            "imu": {"read": self.imu_read, "used": self.k_t.n, "skipped": dict(self.imu_skipped)},
            "gnss": {
                "read": self.fix_read,
                "used": self.k_fx["t"].n,
                "skipped": dict(self.fix_skipped),
            },  # noqa: E501
        }
        log = Log(
            counts, self.log.imu, self.log.fixes, self.log.track, self.log.vel_ned,
            self.log.use, self.log.platform, self.log.platform_how, self.log.time_info,
            self.t0, self.vel_lag, truth,
        )  # fmt: skip
        log.t_first_fix = self.t_first
        return ins, log, self.info


def run_causal(cfg: PfnavConfig, run: CausalRun, req: RunRequest, truth=None) -> Solution:
    """The solution of a causal run that has taken all its samples (its score against
    ``truth``, the fixes' GnssFixes on GPST, where given)."""
    from pfnav.pipeline.solution import strapdown_solution

    ins, log, info = run.finish(truth)
    fixes = run.s.fixes
    # the request with its filter as the run chose it (--filter, else [filter] method)
    req = replace(req, method=run.req.method)
    sol = strapdown_solution(cfg, log, req, run.s, ins, info, fixes, fixes, run.runtime_s,
                             compile_s=run.compile_s)  # fmt: skip
    sol.summary["live_start"] = ins.info["live_start"]
    sol.summary["filter_reason"] = run.method_why
    return sol


def read_records(cfg: PfnavConfig, req: RunRequest) -> tuple[ImuSamples, dict, GnssFixes]:
    """A log's files as the read stage's readers give them, before any check (the IMU on
    GPST with the config's offset, the fixes of ``[gnss] format``): what a causal run
    takes sample by sample. Raw measurements are refused (a causal run takes fixes)."""
    from pfnav.gnss.spp import RAW_FORMATS
    from pfnav.io.fixes import read_fixes
    from pfnav.io.imu_logs import read_imu_log

    if cfg.gnss.format in RAW_FORMATS:
        raise InputError(
            f"--gnss-format {cfg.gnss.format}: a causal run (live, --live-start) takes fixes "
            "(ubx with NAV-PVT, NMEA, RTKLIB .pos), not raw measurements yet"
        )
    imu, time_info = read_imu_log(req.imu, cfg.imu, window_s=causal_window_s(req))
    if imu.w_rad_s is None:
        raise InputError(f"{req.imu}: the 3-D model needs the gyro's three axes")
    fixes = read_fixes(req.gnss, cfg.gnss.format, date_hint_gpst=float(imu.t[0]))
    return imu, time_info, fixes


def causal_window_s(req: RunRequest) -> float:
    """The seconds a causal run decides its start (and a UBX IMU's time base) from."""
    return req.live_start or 60.0


def read_truth(req: RunRequest, t_hint: float) -> GnssFixes | None:
    """The truth's fixes, as a run reads them (None without ``--truth``)."""
    if req.truth is None:
        return None
    from pfnav.io.fixes import read_fixes
    from pfnav.io.validate import validate_fixes

    return validate_fixes(read_fixes(req.truth, "auto", t_hint))


def new_run(cfg: PfnavConfig, req: RunRequest, imu: ImuSamples, time_info: dict, **kw) -> CausalRun:
    """A causal run over ``req`` whose IMU is read by ``imu``'s reader (its time base, its
    skipped lines counted)."""
    run = CausalRun(cfg, req, causal_window_s(req), sources=(str(req.imu), str(req.gnss)),
                    time_info=time_info, **kw)  # fmt: skip
    _skip_all(run.imu_skipped, imu.skipped)
    run.imu_read = imu.rows_read - len(imu)  # the reader's lines skipped; add_imu adds the rest
    return run


def run_files(cfg: PfnavConfig, req: RunRequest) -> Solution:
    """``pfnav run --live-start T``: the log's files through a causal run in one block —
    the solution a live stream of these files ends with (:mod:`pfnav.live`)."""
    imu, time_info, fixes = read_records(cfg, req)
    run = new_run(cfg, req, imu, time_info)
    run.add_imu(imu.t, imu.f_m_s2, imu.w_rad_s)
    run.add_fixes(fixes)
    run.fix_read += fixes.rows_read - len(fixes)
    _skip_all(run.fix_skipped, fixes.skipped)
    run.advance()
    return run_causal(cfg, run, req, read_truth(req, float(imu.t[0])))


def _skip_all(into: dict, skipped: dict) -> None:
    for why, n in skipped.items():
        _skip(into, why, n)
