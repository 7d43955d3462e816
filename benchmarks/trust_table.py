"""Print the table of ``benchmarks/trust_matrix.sh``: per run the filter, the RMSE, the fusion
and the fixes alone at the fixes, forward and smoothed ``coverage_95_position``, the first
window's drift and the run time, with flags: COV (forward outside [0.90, 0.99]), COVS
(smoothed outside [0.85, 0.99]), FIX (2 m fixes, where the truth is independent of them: at
the fixes above the fixes alone in 1-D, above 0.8× them in 3-D). ``in``/``inS``: the coverage
inside the outage windows (forward, smoothed); ``honest``: on the RTK runs, whose truth is the
fixes fed, the whole run's coverage of an honest filter — outside the windows its σ holds the
fixes' own error and covers its distance from them almost surely, so 1 − share·(1 − 0.95)
with ``share`` the windows' part of the run (``pfnav.pipeline.score.coverage_split``). A COV
or COVS over 0.99 there whose window is itself not over-covered (its own in-window figure at
most 0.99) is marked ``(oracle)``."""

import glob
import json
import sys


def _fmt(v) -> str:
    return f"{v:6.3f}" if isinstance(v, (int, float)) else f"{'-':>6s}"


def main(folder: str) -> None:
    cols = ("run", "filt", "rmse", "@fix", "alone", "ratio", "cov", "covS", "in", "inS")
    cols += ("honest", "drift", "t_s")
    print(f"{cols[0]:24s} {cols[1]:5s} " + " ".join(f"{c:>6s}" for c in cols[2:]))
    for f in sorted(glob.glob(f"{folder}/*/summary.json")):
        s = json.load(open(f))
        name = f.split("/")[-2]
        o = (s.get("outages") or [{}])[0]
        sm = s.get("smoothed") or {}
        at = s.get("rmse_position_at_fixes_m") or float("nan")
        alone = s.get("rmse_gnss_only_m") or float("nan")
        ratio = at / alone if alone and alone > 0 else float("nan")
        cov, covs = s.get("coverage_95_position"), sm.get("coverage_95_position")
        split = s.get("coverage_95_position_split") or {}
        split_s = sm.get("coverage_95_position_split") or {}
        honest = None
        if "rtk" in name and split.get("share_in_outages") is not None:
            honest = 1.0 - split["share_in_outages"] * 0.05
        flag = []
        for c, lo, tag, part in ((cov, 0.90, "COV", split), (covs, 0.85, "COVS", split_s)):
            if c is not None and not lo <= c <= 0.99:
                # excused only where the truth is the fixes fed and the window itself is not
                # over-covered: the excess is then the part outside the window
                c_in = part.get("in_outages")
                oracle = honest is not None and c > 0.99 and c_in is not None and c_in <= 0.99
                flag.append(f"{tag}(oracle)" if oracle else tag)
        if "deg2" in name and not ratio <= (1.0 if "-1d" in name else 0.8):
            flag.append("FIX")
        row = [s.get("rmse_position_m"), at, alone]
        print(
            f"{name:24s} {str(s.get('filter')):5s} {' '.join(_fmt(v) for v in row)} "
            f"{ratio:6.2f} {_fmt(cov)} {_fmt(covs)} {_fmt(split.get('in_outages'))} "
            f"{_fmt(split_s.get('in_outages'))} {_fmt(honest)} {_fmt(o.get('drift_m'))} "
            f"{s.get('runtime_s', 0):6.0f} {' '.join(flag)}"
        )


if __name__ == "__main__":
    main(sys.argv[1])
