"""EKF consistency against simulation truth (scoring only): NEES of the rate and calibration
states at the end of a recording, and worlds whose calibration errors are drawn from the
filter's prior (the textbook Monte Carlo test). Used by benchmarks/bench_consistency.py and the
tests.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..config.builtin import builtin_path
from ..config.tables import Table
from ..ekf.output import OBSERVED_FRACTION
from ..ekf.replay import replay
from ..model.inertia import principal_axes
from ..telemetry.mcap_io import Recording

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


# drawn_world: each seed's world draws the calibration errors from the filter's prior (the
# textbook NEES test: then the prior-held directions are chi2 as well). Sigmas: config/filter.toml.
DRAWN = {"bias_m_s2": "accel_bias_m_s2", "scale": "accel_scale", "temperature_m_s2_per_degC": "accel_terms",
         "box_temperature_m_s2_per_degC": "accel_terms", "dip_shift_m_s2_per_V": "accel_terms"}


def drawn_world(seed: int, folder: Path) -> Path:
    """The built-in world with the accelerometer errors, gyro bias and zero-spin c.m. drawn from the prior."""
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
            v = np.array([float(x) for x in line.split("[", 1)[1].split("]")[0].split(",")])
            v = v + rng.normal(0.0, sig.raw("cm_m"), 3)
            line = f"zero_spin_m = [{', '.join(f'{x:.6e}' for x in v)}]"
        lines.append(line)
    out = folder / f"world_{seed}.toml"
    out.write_text("\n".join(lines) + "\n")
    return out
