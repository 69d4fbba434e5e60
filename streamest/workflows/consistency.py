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
from ..ekf.output import OBSERVED_FRACTION, mean_nis, truth_check
from ..ekf.replay import replay
from ..telemetry.mcap_io import Recording

CHECKED = ("rate_rad_s", "cm_m", "accel_bias_m_s2", "accel_scale", "inertia_ratios", "gyro_bias_rad_s")
EXTRA = ("torque_N_m",)  # not a calibration state; its NEES is printed on its own line


def nees_of(run, rec: Recording, checked: tuple[str, ...] = CHECKED) -> dict:
    """NEES of a finished replay against the truth its recording carries: over the checked states
    (nees, dof), over those the filter reports as observed (observed_nees, observed_dof), and of
    the EXTRA states (extra_nees, extra_dof). The errors are output.truth_check's."""
    tc = truth_check(run, rec)
    L = run.model.layout

    def block(names):
        names = [k for k in names if k in tc and L.has(k)]
        if not names:
            return np.zeros(0, int), np.zeros(0)
        return (np.concatenate([np.arange(L.n)[L.slices[k]] for k in names]),
                np.concatenate([np.asarray(tc[k]["error"]) for k in names]))

    def value(i, e):
        return float(e @ np.linalg.solve(run.P[np.ix_(i, i)], e)) if len(e) else float("nan")

    ie, ee = block(EXTRA)
    idx, e = block(checked)
    # The simulated errors are the world's fixed values, not draws from the filter's prior, so in
    # the directions the prior still holds (reported "not yet observed") the error is not a chi2
    # variate; the observed states are where consistency is testable.
    obs = np.sqrt(np.diag(run.P)[idx]) < OBSERVED_FRACTION * L.initial_sigma[idx]
    return {"nees": value(idx, e), "dof": len(e), "observed_nees": value(idx[obs], e[obs]),
            "observed_dof": int(obs.sum()), "extra_nees": value(ie, ee), "extra_dof": len(ee)}


def nees(path: Path, model: str | None = None, checked: tuple[str, ...] = CHECKED
         ) -> tuple[float, int, np.ndarray, float, int, float]:
    """Replay, then: NEES of the checked states at the end of the recording, their count, the mean
    NIS per sensor, the NEES and count over the checked states the filter reports as observed,
    and the NEES of the EXTRA states (3 dof)."""
    run = replay(path, model)
    r = nees_of(run, Recording(path), checked)
    return (r["nees"], r["dof"], mean_nis(run.stats), r["observed_nees"], r["observed_dof"],
            r["extra_nees"])


# drawn_world: each seed's world draws the calibration errors from the filter's prior (the
# textbook NEES test: then the prior-held directions are chi2 as well). Sigmas: config/filter.toml.
DRAWN = {"bias_m_s2": "accel_bias_m_s2", "scale": "accel_scale", "temperature_m_s2_per_degC": "accel_terms",
         "box_temperature_m_s2_per_degC": "accel_terms", "dip_shift_m_s2_per_V": "bus_voltage_dip"}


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
