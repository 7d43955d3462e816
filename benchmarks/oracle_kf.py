"""The floor under the outage drift of the default simulation: an extended Kalman filter that
knows the simulator's exact error structure.

    python benchmarks/oracle_kf.py [--seeds 20]

States [d, v, a, b0, b_gm, s0, s_gm, e]: the turn-on bias and scale factor as constants, their
in-run parts as Gauss-Markov states with the simulator's own σ and τ, the GNSS error as a
Gauss-Markov state plus its white part — everything the along-track model folds into one
state each. It prints the median and maximum |error| at the end of a 20 s outage at 60 s
(the same ``drift_m`` as ``pfnav run``), next to the error the outage starts with.
A reference, not a product: a plain loop over samples.
"""

from __future__ import annotations

import argparse

import numpy as np

from pfnav.config import PfnavConfig
from pfnav.evaluate.outages import Outage, end_index
from pfnav.filters.sequential import initial_guess
from pfnav.sim.drive1d import simulate


def run(seed: int, cfg: PfnavConfig, jerk: float = 1.0) -> tuple[float, float, float]:
    sim = simulate(cfg.simulation, seed)
    c = sim.config
    a0, a1 = Outage(60.0, 20.0).window(sim.gnss_t[0])
    keep = ~((sim.gnss_t >= a0) & (sim.gnss_t < a1))
    gt, gd = sim.gnss_t[keep], sim.gnss_d[keep]
    d0, v0 = initial_guess(gt, gd)
    x = np.array([d0, v0, 0, 0, 0, 0, 0, 0.0])
    p = np.diag(
        [
            9,
            1,
            0,
            c.bias_turn_on**2 / 3,
            c.bias_sigma**2,
            c.scale_turn_on**2 / 3,
            c.scale_sigma**2,
            c.gnss_gm_sigma_m**2,
        ]
    )
    r_gnss = c.gnss_white_sigma_m**2
    t = sim.imu_t
    est, sd = np.empty(t.size), np.empty(t.size)
    g, t_last = 0, None
    for k in range(t.size):
        tp = t[k - 1] if k else t[0]
        dt = t[k] - tp
        while g < gt.size and gt[g] <= t[k]:
            if t_last is not None:
                be = np.exp(-(gt[g] - t_last) / c.gnss_gm_tau_s)
                x[7] *= be
                p[7, :] *= be
                p[:, 7] *= be
                p[7, 7] += c.gnss_gm_sigma_m**2 * (1 - be * be)
            t_last = gt[g]
            tau = gt[g] - tp
            h = np.array([1, tau, tau * tau / 2, 0, 0, 0, 0, 1.0])
            s = h @ p @ h + r_gnss
            kg = p @ h / s
            x += kg * (gd[g] - h @ x)
            p -= np.outer(kg, h @ p)
            g += 1
        if dt > 0:
            f = np.eye(8)
            f[0, 1], f[0, 2], f[1, 2] = dt, dt * dt / 2, dt
            bb, bs = np.exp(-dt / c.bias_tau_s), np.exp(-dt / c.scale_tau_s)
            f[4, 4], f[6, 6] = bb, bs
            q = np.zeros((8, 8))
            q[2, 2] = jerk**2 * dt + (cfg.model.prior_a_sigma**2 if k == 1 else 0.0)
            q[4, 4] = c.bias_sigma**2 * (1 - bb * bb)
            q[6, 6] = c.scale_sigma**2 * (1 - bs * bs)
            x = f @ x
            p = f @ p @ f.T + q
            gain = 1 + x[5] + x[6]
            h = np.array([0, 0, gain, 1, 1, x[2], x[2], 0])
            r = c.acc_noise_density**2 / dt
            s = h @ p @ h + r
            kg = p @ h / s
            x += kg * (sim.acc_x[k] - (gain * x[2] + x[3] + x[4]))
            p -= np.outer(kg, h @ p)
        est[k], sd[k] = x[0], np.sqrt(p[0, 0])
    err = est - sim.truth["d"]
    return abs(err[end_index(t, a1)]), abs(err[end_index(t, a0)]), np.mean(np.abs(err) <= 2 * sd)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    cfg = PfnavConfig()
    r = np.array([run(s, cfg) for s in range(1, args.seeds + 1)])
    print(
        f"exact-structure EKF, seeds 1..{args.seeds}, outage 60:20: drift median "
        f"{np.median(r[:, 0]):.2f} m, max {r[:, 0].max():.2f} m; error at the outage's start "
        f"median {np.median(r[:, 1]):.2f} m; 2-sigma coverage median {np.median(r[:, 2]):.3f}"
    )


if __name__ == "__main__":
    main()
