"""What a run asks of the machine, checked before it is taken: the memory of the particles and
of the smoother's records, and (along the track) the time the particles would take.

Two checks share these figures: one before anything is read (:func:`check_run_resources`,
from the input files' sizes: a bound, for the whole log), and one on the log's true size
once it is read (the filter stages call :func:`check_along_track` and
:func:`check_strapdown`), which also covers a cut (``--from``/``--to``)."""

from __future__ import annotations

from pathlib import Path

from pfnav.io.tables import InputError

GIB = 2.0**30
# throughput of the along-track particle filters on one core [particle-steps/s]
# (benchmarks/bench_pf.py: the PF 3·10⁷ up to N = 10⁵ and 2·10⁷ at N = 10⁶; the RBPF, whose
# particles each carry a Kalman filter, 1.4·10⁶: benchmarks/smoothers.py), and what the
# smoother's replay adds (the same benchmark: PF 0.18 s against 0.052 s forward, RBPF 4.2 s
# against 1.0 s)
PARTICLE_STEPS_PER_S = {"pf": 2.0e7, "rbpf": 1.4e6}
SMOOTHER_TIME_FACTOR = {"pf": 4.5, "rbpf": 5.2}


def machine_memory_bytes() -> float:
    """The memory this process may have [bytes]: the machine's physical memory, or the
    address-space limit set on the process (``ulimit -v``) where that is smaller (inf where
    the system says neither)."""
    import os

    try:
        have = float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        have = float("inf")
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY and soft > 0:
            have = min(have, float(soft))
    except (ImportError, OSError, ValueError):
        pass
    return have


def check_memory(need: float, what: str, detail: str = "") -> None:
    """Refuse a run whose arrays would need ``need`` [bytes] when that is more than 80 % of the
    machine's memory — before allocating, with the figures, rather than a MemoryError (or the
    kernel's OOM killer) after minutes. ``what`` names the option at fault first."""
    have = machine_memory_bytes()
    if need > 0.8 * have:
        raise InputError(
            f"{what} would need about {need / GIB:.1f} GiB of memory{detail}, and this process "
            f"may have {have / GIB:.1f} GiB: fewer particles, or a shorter log (--from/--to)"
        )


def check_particle_memory(n: int, bytes_each: float, what: str) -> None:
    """Refuse ``n`` particles of ``bytes_each`` [bytes] each (see :func:`check_memory`)."""
    check_memory(n * bytes_each, f"--particles {n}: the {what}")


def along_track_bytes(
    method: str, particles: int, snapshots: int, imu_samples: int, fixes: int, smooth: bool
) -> tuple[float, float]:
    """The along-track filter's memory [bytes]: (forward, smoother), for ``imu_samples`` IMU
    samples and ``fixes`` fixes. The smoother's part is what it stores (its records per IMU
    sample and per fix, :func:`pfnav.filters.particle_smoother.new_records`, the RBPF's
    ancestors, the Kalman records of ``kalman_steps``) and what its backward pass and replay
    allocate; the forward part is the cloud, its resampled copy and the snapshots', and the
    per-sample outputs and the step plan (mean, σ, ESS, dt, the fixes' indices: 160 B a
    sample). Measured against the peak of numpy's allocations (tracemalloc) on a 40 s log:
    0.9–1.5 of it (``tests/test_cli.py``)."""
    n, k, m = float(particles), float(imu_samples), float(fixes)
    out = 160.0 * k
    if method == "pf":
        forward = 64.0 * (5 + snapshots) * n + out
        # records: per fix the shared 3×3, (β, σ), the gain, N innovations, a flag; per step
        # the 3×3, the resampling slot and room for N ancestors; the backward pass and replay:
        # per step ψ, var, anchor and the smoothed moments, per anchor (the start, each fix,
        # each resampling — taken as one per fix) N weights and N 3-vectors
        smoother = (113.0 + 8 * n) * m + (88.0 + 8 * n) * k + (184.0 * k) + 2 * 32.0 * n * m
    elif method == "rbpf":
        forward = 64.0 * (5 + snapshots) * 3 * n + out
        # per step the resampling slot and N ancestors; for the ≤ 16 lines their particle and
        # S per step; one line's Kalman smoother at a time (368 B a record, twice: the blocks'
        # records are joined, 96 B its pass) and the mixture's moments (200 B a step)
        smoother = (8.0 + 8 * n) * k + 16 * 16.0 * k + 832.0 * (k + m) + 200.0 * k
    else:
        forward = 48.0 + 288.0 + out
        # kalman_steps: x, P, what and the step per prediction (each IMU sample and fix: 368 B,
        # twice, as the blocks' records are joined), the RTS pass's smoothed x and variance
        # (96 B), and the outputs
        smoother = 832.0 * (k + m) + 80.0 * k
    return forward, (smoother if smooth else 0.0)


def strapdown_bytes(
    method: str, particles: int, n_states: int, imu_samples: int, fixes: int, smooth: bool
) -> tuple[float, float]:
    """The 3-D filter's memory [bytes]: (forward, smoother). Forward: each navigator's
    covariance three times over (its own, the update's, the resampled copy) and its nominal
    state. The EKF's smoother keeps per covariance propagation P and Φ in single precision,
    Q's diagonal and the fed-back correction (:func:`pfnav.filters.ins.smoother_records`),
    and its pass three n-vectors more; propagations are counted as one per IMU sample and
    fix (a bound: they run at 20 Hz and at each update). The RBPF's smoother records each
    fix's possible resampling (its sample, N ancestors, N jitters:
    :func:`pfnav.filters.ins.line_records`), then replays ≤ 16 lines one at a time as the
    EKF, keeping each line's smoothed solution (about 300 B an IMU sample)."""
    n, s = float(particles if method == "rbpf" else 1), float(n_states)
    k, m = float(imu_samples), float(fixes)
    forward = (3 * 8.0 * s * s + 1024) * n + 300.0 * k
    if not smooth:
        return forward, 0.0
    ekf = (2 * 4.0 * s * s + 2 * 8.0 * s + 8 + 3 * 8.0 * s) * (k + m)
    if method != "rbpf":
        return forward, ekf
    return forward, (8.0 + 16 * n) * m + ekf + 16 * 300.0 * k


def check_along_track(
    method: str,
    particles: int,
    snapshots: int,
    imu_samples: int,
    fixes: int,
    smooth: bool,
    max_hours: float,
    estimated: bool = False,
) -> None:
    """Refuse an along-track run that would not fit in memory (the filter's and, with
    ``smooth``, its smoother's records) or whose particles would take more than
    ``max_hours`` [h] on one core at the measured throughput (``PARTICLE_STEPS_PER_S``).
    ``estimated``: the sizes are bounds from the files, before they are read."""
    size = f"{'about ' if estimated else ''}{imu_samples} IMU samples and {fixes} fixes"
    forward, smoother = along_track_bytes(method, particles, snapshots, imu_samples, fixes, smooth)
    who = f"the along-track {method}"
    if method in ("pf", "rbpf"):
        who = f"--particles {particles}: {who}"
    if smooth:
        check_memory(
            forward + smoother,
            f"{who} and its smoother (--smooth)",
            f" ({forward / GIB:.1f} GiB the filter, {smoother / GIB:.1f} GiB the smoother's "
            f"records, for {size})",
        )
    else:
        check_memory(forward, who, f" (for {size})")
    if method not in PARTICLE_STEPS_PER_S:
        return
    hours = particles * float(imu_samples) / PARTICLE_STEPS_PER_S[method] / 3600.0
    if smooth:
        hours *= SMOOTHER_TIME_FACTOR[method]
    if hours > max_hours:
        rate = PARTICLE_STEPS_PER_S[method]
        raise InputError(
            f"{who}{' with --smooth' if smooth else ''} would take at least {hours:.1f} h on one "
            f"core ({particles} particles × {size}, at {rate:.1e} particle-steps/s), more than "
            f"[filter] max_runtime_h = {max_hours:g}: fewer particles, a shorter log "
            "(--from/--to), or a larger max_runtime_h"
        )


def check_strapdown(
    method: str, particles: int, n_states: int, imu_samples: int, fixes: int, smooth: bool
) -> None:
    """Refuse a 3-D run whose navigators (and with ``smooth`` the smoother's records) would
    not fit in memory (see :func:`strapdown_bytes`)."""
    forward, smoother = strapdown_bytes(method, particles, n_states, imu_samples, fixes, smooth)
    who = f"--particles {particles}: the strapdown RBPF" if method == "rbpf" else "the 3-D EKF"
    if smooth:
        check_memory(
            forward + smoother,
            f"{who} and its smoother (--smooth)",
            f" ({forward / GIB:.1f} GiB the filter, {smoother / GIB:.1f} GiB the smoother's "
            f"records, for {imu_samples} IMU samples and {fixes} fixes)",
        )
    else:
        check_memory(forward, who)


def _rows(path: Path, binary_record: int) -> int:
    """How many records a file can hold at most: its lines (a text log), or its size over
    the smallest record (a binary log: UBX)."""
    with open(path, "rb") as fh:
        head = fh.read(4096)
        binary = b"\x00" in head or head.startswith(b"\xb5\x62")
        if binary:
            return max(1, Path(path).stat().st_size // binary_record)
        n = head.count(b"\n")
        while chunk := fh.read(1 << 22):
            n += chunk.count(b"\n")
    return n + 1


def check_run_resources(cfg, req) -> None:
    """The memory and time check of a run before anything is read: the log's size from its
    files (their lines, or a binary file's size over its smallest record: 16 B an ESF
    measurement, 100 B a NAV-PVT) and the model the run will take
    (:func:`pfnav.pipeline.read.planned_model`). A cut (``--from``/``--to``) is checked
    after the read, on what is left."""
    from pfnav.pipeline.read import planned_model

    if req.span is not None and any(v is not None for v in req.span):
        return
    model = planned_model(cfg, req)
    if model is None:
        return  # the read names the file and why
    imu_samples, fixes = _rows(req.imu, 16), _rows(req.gnss, 100)
    if model == "along-track":
        from pfnav.pipeline.start_along_track import along_track_method, sensor_log

        method = along_track_method(cfg, req.method, sensor_log(cfg, req.imu))[0]
        check_along_track(
            method, cfg.filter.particles, len(cfg.filter.snapshots_s), imu_samples, fixes,
            req.smooth, cfg.filter.max_runtime_h, estimated=True,
        )  # fmt: skip
    else:
        from pfnav.models.strapdown import StrapdownModel

        n_states = StrapdownModel.from_config(cfg.strapdown).n_states
        from pfnav.pipeline.start_strapdown import strapdown_method

        method = strapdown_method(cfg, req)[0]
        check_strapdown(method, cfg.filter.particles, n_states, imu_samples, fixes, req.smooth)
