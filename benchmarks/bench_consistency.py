"""Monte Carlo consistency of the EKF: NEES of the rate and calibration states against the truth,
and NIS of the innovations, over many seeds (issue 4: NEES inside its 95 % chi-squared bounds on
at least 18 of 20 seeds).
Run:  python benchmarks/bench_consistency.py [--scenario steady] [--hours 1] [--seeds 20] [--draw-truth]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import chi2

import streamest
from streamest.report.consistency import CHECKED, drawn_world, nees

def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="steady")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--model", help="EKF model file (default: the built-in config/filter.toml)")
    ap.add_argument("--draw-truth", action="store_true",
                    help="draw each seed's calibration errors from the filter's prior (full-state NEES test)")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="streamest-mc-"))
    values, nis_all, obs_values, extras = [], [], [], []
    dim = 0
    for seed in range(1, args.seeds + 1):
        path = out / f"{args.scenario}_{seed}.mcap"
        world = drawn_world(seed, out) if args.draw_truth else None
        streamest.simulate(args.scenario, path, hours=args.hours, seed=seed, world=world)
        v, dim, nis, vo, do, ex = nees(path, args.model)
        values.append(v)
        extras.append(ex)
        obs_values.append((vo, do))
        nis_all.append(nis)
        path.unlink()
    lo, hi = chi2.ppf([0.025, 0.975], dim)
    inside = sum(lo <= v <= hi for v in values)
    print(f"{args.scenario} {args.hours:g} h x {args.seeds} seeds, NEES of {dim} states "
          f"({', '.join(CHECKED)}): 95 % bounds [{lo:.1f}, {hi:.1f}]")
    print("  NEES per seed: " + " ".join(f"{v:.1f}" for v in values))
    print(f"  inside the bounds: {inside} of {args.seeds} (target >= 18 of 20); mean NEES {np.mean(values):.1f} "
          f"(expected {dim})")
    inside_o = sum(chi2.ppf(0.025, d) <= v <= chi2.ppf(0.975, d) for v, d in obs_values)
    print("  over the observed states only (sigma < half the prior): NEES/dof per seed "
          + " ".join(f"{v:.1f}/{d}" for v, d in obs_values))
    print(f"  inside their 95 % bounds: {inside_o} of {args.seeds}; mean NEES/dof "
          f"{np.mean([v / d for v, d in obs_values]):.2f}")
    lo3, hi3 = chi2.ppf([0.025, 0.975], 3)
    print("  torque (not a calibration state) NEES per seed: " + " ".join(f"{v:.1f}" for v in extras)
          + f"; inside [{lo3:.2f}, {hi3:.1f}]: {sum(lo3 <= v <= hi3 for v in extras)} of {args.seeds}")
    print(f"  mean NIS per sensor over seeds: {np.round(np.mean(nis_all, axis=0), 2)}")


if __name__ == "__main__":
    main()
