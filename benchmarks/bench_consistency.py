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
from streamest.ekf.output import OBSERVED_FRACTION
from streamest.ekf.replay import replay
from streamest.model.inertia import principal_axes
from streamest.telemetry.mcap_io import Recording

CHECKED = ("rate_rad_s", "cm_m", "accel_bias_m_s2", "accel_scale", "inertia_ratios", "gyro_bias_rad_s")
EXTRA = ("torque_N_m",)  # not a calibration state; its NEES is printed on its own line


def nees(path: Path, model: str | None = None, checked: tuple[str, ...] = CHECKED
         ) -> tuple[float, int, np.ndarray, float, int, float]:
    """NEES of the checked states at the end of the recording, their count, the mean NIS per
    sensor, the NEES and count over the checked states the filter reports as observed, and the
    NEES of the EXTRA states (3 dof)."""
    run = replay(path, model)
    rec = Recording(path)
    md = rec.metadata("streamest.simulation")
    tr = rec.read_truth(start_s=run.t_last - 2)
    L = run.model.layout
    names = run.body.accel_names
    kin, st = tr["/truth/kinematics"], tr["/truth/state"]
    p = principal_axes(np.array(md["inertia_kg_m2"]))
    truth = {"rate_rad_s": kin.rate_rad_s[np.searchsorted(kin.t_s, run.t_last).clip(0, len(kin) - 1)],
             "cm_m": st.cm_m[-1],
             "torque_N_m": st.torque_N_m[-1],
             "accel_bias_m_s2": np.array([md["accel_errors"][n]["bias"] for n in names]),
             "accel_scale": np.array([md["accel_errors"][n]["scale"] for n in names]),
             "inertia_ratios": p.moments_kg_m2[:2] / run.body.preflight_major_moment_kg_m2,
             "gyro_bias_rad_s": np.array(md["gyro_bias_rad_s"])}
    def block(names):
        i = np.concatenate([np.arange(L.n)[L.slices[k]] for k in names if L.has(k)])
        return i, np.concatenate([run.x[L.slices[k]] - truth[k] for k in names if L.has(k)])

    ie, ee = block(EXTRA)
    extra = float(ee @ np.linalg.solve(run.P[np.ix_(ie, ie)], ee))
    idx, e = block(checked)
    P = run.P[np.ix_(idx, idx)]
    # The simulated errors are the world's fixed values, not draws from the filter's prior, so in
    # the directions the prior still holds (reported "not yet observed") the error is not a chi2
    # variate; the observed states are where consistency is testable.
    obs = np.sqrt(np.diag(P)) < OBSERVED_FRACTION * L.initial_sigma[idx]
    Po = P[np.ix_(obs, obs)]
    return (float(e @ np.linalg.solve(P, e)), len(e), run.stats[2] / np.maximum(run.stats[0], 1),
            float(e[obs] @ np.linalg.solve(Po, e[obs])), int(obs.sum()), extra)


# With --draw-truth each seed's world draws the calibration errors from the filter's prior (the
# textbook NEES test: then the prior-held directions are chi2 as well). Sigmas: config/filter.toml.
DRAWN = {"bias_m_s2": "accel_bias_m_s2", "scale": "accel_scale", "temperature_m_s2_per_degC": "accel_terms",
         "box_temperature_m_s2_per_degC": "accel_terms", "dip_shift_m_s2_per_V": "accel_terms"}


def drawn_world(seed: int, folder: Path) -> Path:
    """The built-in world with the accelerometer errors, gyro bias and zero-spin c.m. drawn from the prior."""
    import re

    from streamest.config.builtin import builtin_path
    from streamest.config.tables import Table

    sig = Table.load(builtin_path("filter.toml")).table("initial_sigma")
    rng = np.random.default_rng(10_000 + seed)
    world = builtin_path("sloshsat_sim.toml")
    lines, section = [], ""
    for line in world.read_text().splitlines():
        m = re.match(r"^\[(.+)\]", line)
        if m:
            section = m.group(1)
        key = line.split("=")[0].strip()
        if line.startswith("body ="):
            line = f'body = "{builtin_path("sloshsat.toml")}"'
        elif section.startswith("accelerometers.") and key in DRAWN:
            line = f"{key} = {rng.normal(0.0, sig.raw(DRAWN[key])):.6e}"
        elif section == "gyro" and key == "bias_rad_s":
            line = f"bias_rad_s = [{', '.join(f'{v:.6e}' for v in rng.normal(0.0, sig.raw('gyro_bias_rad_s'), 3))}]"
        elif section == "cm" and key == "zero_spin_m":
            v = np.array(eval(line.split("=", 1)[1])) + rng.normal(0.0, sig.raw("cm_m"), 3)
            line = f"zero_spin_m = [{', '.join(f'{x:.6e}' for x in v)}]"
        lines.append(line)
    out = folder / f"world_{seed}.toml"
    out.write_text("\n".join(lines) + "\n")
    return out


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
