"""Monte Carlo consistency of the EKF: NEES of the rate and calibration states against the truth,
and NIS of the innovations, over many seeds (issue 4: NEES inside its 95 % chi-squared bounds on
at least 18 of 20 seeds).
Run:  python benchmarks/bench_consistency.py [--scenario steady] [--hours 1] [--seeds 20]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import chi2

import streamest
from streamest.ekf.output import OBSERVED_FRACTION
from streamest.ekf.replay import replay
from streamest.model.inertia import principal_axes
from streamest.telemetry.mcap_io import Recording

CHECKED = ("rate_rad_s", "cm_m", "accel_bias_m_s2", "accel_scale", "inertia_ratios", "gyro_bias_rad_s")


def nees(path: Path) -> tuple[float, int, np.ndarray, float, int]:
    """NEES of the checked states at the end of the recording, their count, the mean NIS per
    sensor, and the NEES and count over the checked states the filter reports as observed."""
    run = replay(path)
    rec = Recording(path)
    md = rec.metadata("streamest.simulation")
    tr = rec.read_truth(start_s=run.t_last - 2)
    L = run.model.layout
    names = run.body.accel_names
    kin, st = tr["/truth/kinematics"], tr["/truth/state"]
    p = principal_axes(np.array(md["inertia_kg_m2"]))
    truth = {"rate_rad_s": kin.rate_rad_s[np.searchsorted(kin.t_s, run.t_last).clip(0, len(kin) - 1)],
             "cm_m": st.cm_m[-1],
             "accel_bias_m_s2": np.array([md["accel_errors"][n]["bias"] for n in names]),
             "accel_scale": np.array([md["accel_errors"][n]["scale"] for n in names]),
             "inertia_ratios": p.moments_kg_m2[:2] / run.body.preflight_major_moment_kg_m2,
             "gyro_bias_rad_s": np.array(md["gyro_bias_rad_s"])}
    idx = np.concatenate([np.arange(L.n)[L.slices[k]] for k in CHECKED if L.has(k)])
    e = np.concatenate([run.x[L.slices[k]] - truth[k] for k in CHECKED if L.has(k)])
    P = run.P[np.ix_(idx, idx)]
    # The simulated errors are the world's fixed values, not draws from the filter's prior, so in
    # the directions the prior still holds (reported "not yet observed") the error is not a chi2
    # variate; the observed states are where consistency is testable.
    obs = np.sqrt(np.diag(P)) < OBSERVED_FRACTION * L.initial_sigma[idx]
    Po = P[np.ix_(obs, obs)]
    return (float(e @ np.linalg.solve(P, e)), len(e), run.stats[2] / np.maximum(run.stats[0], 1),
            float(e[obs] @ np.linalg.solve(Po, e[obs])), int(obs.sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="steady")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="streamest-mc-"))
    values, nis_all, obs_values = [], [], []
    dim = 0
    for seed in range(1, args.seeds + 1):
        path = out / f"{args.scenario}_{seed}.mcap"
        streamest.simulate(args.scenario, path, hours=args.hours, seed=seed)
        v, dim, nis, vo, do = nees(path)
        values.append(v)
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
    print(f"  mean NIS per sensor over seeds: {np.round(np.mean(nis_all, axis=0), 2)}")


if __name__ == "__main__":
    main()
