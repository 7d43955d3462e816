"""Throughput of the compiled particle filter: particle-steps per second and real-time factor.

    python benchmarks/bench_pf.py [--max-exp 6] [--repeat 3]

For N = 10², 10³, …, 10^max-exp it runs the default filter (optimal proposal, ESS-triggered
systematic resampling, roughening) on the default simulated drive (100 Hz accelerometer, 4 Hz
GPS) after one warm-up run that compiles the kernels, and prints the best of ``--repeat``
timings. Large N run on a leading slice of the drive so that each timing takes a few seconds;
the real-time factor is the simulated time covered divided by the wall time. The kernels are
single-threaded: this is one core. It also prints the peak resident memory, which grows with N
(the particle array and one resampling buffer), not with the number of samples.
"""

from __future__ import annotations

import argparse
import resource
import time

from pfnav.config import PfnavConfig
from pfnav.filters.particle import ParticleFilterSettings, run_particle_filter
from pfnav.models.along_track import AlongTrackModel
from pfnav.sim.drive1d import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-exp", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--budget", type=float, default=2e8, help="particle-steps per timing")
    args = ap.parse_args()

    cfg = PfnavConfig()
    sim = simulate(cfg.simulation, seed=1)
    model = AlongTrackModel.from_config(cfg.model)
    span = sim.imu_t[-1] - sim.imu_t[0]
    print(f"drive: {sim.imu_t.size} IMU samples over {span:.0f} s, {sim.gnss_t.size} fixes")
    print(
        f"{'N':>9} {'steps':>7} {'sim s':>7} {'wall s':>8} {'particle-steps/s':>17} "
        f"{'real-time x':>12} {'peak RSS MB':>12}"
    )
    for e in range(2, args.max_exp + 1):
        n = 10**e
        steps = int(min(sim.imu_t.size, max(500, args.budget // n)))
        sel_g = sim.gnss_t <= sim.imu_t[steps - 1]
        settings = ParticleFilterSettings.from_config(
            cfg.filter.model_copy(update={"particles": n})
        )

        def once(settings=settings, steps=steps, sel_g=sel_g):
            t0 = time.perf_counter()
            run_particle_filter(
                model,
                settings,
                sim.imu_t[:steps],
                sim.acc_x[:steps],
                sim.gnss_t[sel_g],
                sim.gnss_d[sel_g],
            )
            return time.perf_counter() - t0

        once()  # compile / warm up
        wall = min(once() for _ in range(args.repeat))
        covered = float(sim.imu_t[steps - 1] - sim.imu_t[0])
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(
            f"{n:>9} {steps:>7} {covered:>7.1f} {wall:>8.3f} {n * steps / wall:>17.3e} "
            f"{covered / wall:>12.1f} {rss:>12.0f}"
        )


if __name__ == "__main__":
    main()
