"""The batch calibration end to end: recordings -> interval database -> calibration loop ->
inertia and torque -> leak -> gyro check -> one results dictionary (documented in docs/method.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..config.body import Body
from ..effects import REGISTRY
from ..model import identification
from ..model.error_model import TERM_KEYS
from ..model.inertia import principal_axes
from ..model.sensor_output import lowpass_noise_gain
from ..spec.model_file import load_model
from ..telemetry.frames import Telemetry
from ..telemetry.mcap_io import Recording
from . import effect_regressors as er, global_fit, gyro_check, leak, spin_torque
from .calibrate import calibrate
from .database import IntervalData, PassData, build
from .effect_regressors import torque_column
from .intervals import MIN_S, TARGET_CYCLES
from .regression import residual_projector

GROUP_GAP_S = 1.0  # intervals tiled from one quiet segment touch; a larger gap starts a new group


def _groups(db: list[IntervalData]) -> list[list[int]]:
    """Contiguous runs of intervals at one spin rate and HPT state (the paper's case 1, case 2)."""
    out: list[list[int]] = []
    for j, iv in enumerate(db):
        if out:
            prev = db[out[-1][-1]]
            same = (prev.source == iv.source and iv.t0_s - prev.t1_s < GROUP_GAP_S
                    and (prev.hpt_bar > 1.0) == (iv.hpt_bar > 1.0))
            if same:
                out[-1].append(j)
                continue
        out.append([j])
    return out


def _gyro_checks(passes: list[PassData], sols_by_index: dict) -> list[dict]:
    """Per pass, the longest run of intervals: dips against the raw gyro and the iterated rate."""
    out = []
    for pd in passes:
        groups = _groups(pd.intervals)
        if not groups or pd.housekeeping is None:
            continue
        longest = max(groups, key=lambda g: pd.intervals[g[-1]].t1_s - pd.intervals[g[0]].t0_s)
        ivs = [pd.intervals[i] for i in longest]
        t0, t1 = ivs[0].t0_s, ivs[-1].t1_s
        grid = np.arange(t0, t1, 0.5)
        raw, iterated = np.zeros_like(grid), np.zeros_like(grid)
        for iv in ivs:
            sel = (grid >= iv.t0_s) & (grid < iv.t1_s)
            w = iv.fit.rates(grid[sel])
            raw[sel] = np.linalg.norm(w, axis=1)
            iterated[sel] = np.linalg.norm(w + sols_by_index[iv.index].rate_correction_rad_s, axis=1)
        c_raw = gyro_check.check(pd.housekeeping, t0, t1, grid, raw)
        c_it = gyro_check.check(pd.housekeeping, t0, t1, grid, iterated)
        if c_raw:
            out.append({"source": pd.source, "gyro": c_raw, "iterated_rate": c_it})
    return out


def database(paths: list[str | Path], body: Body | None, say: Callable[[str], None]
             ) -> tuple[list[PassData], list[IntervalData], Body]:
    """Read and preprocess the recordings, select their near-steady intervals: passes, intervals, body."""
    sources = []
    for path in paths:
        rec = Recording(path)
        body = body or rec.body()
        say(f"reading {path}")
        sources.append((str(path), rec.read()))
    return database_of(sources, body, say)


def database_of(sources: list[tuple[str, Telemetry]], body: Body, say: Callable[[str], None] = lambda _s: None
                ) -> tuple[list[PassData], list[IntervalData], Body]:
    """Preprocess each source's telemetry, select its near-steady intervals: passes, intervals, body."""
    passes: list[PassData] = []
    db: list[IntervalData] = []
    paths = [s for s, _t in sources]
    for path, tel in sources:
        if not len(tel.frames):
            raise ValueError(f"{path}: no MSS frames")
        say(f"preprocessing {path}")
        for pd in build(tel, body, str(path), first_index=len(db)):
            passes.append(pd)
            db.extend(pd.intervals)
    if not db:
        why: dict[str, float] = {}
        for pd in passes:
            for k, v in pd.excluded_s.items():
                why[k] = why.get(k, 0.0) + v
        detail = ", ".join(f"{k.replace('_', ' ')} {v:.0f} s" for k, v in why.items() if v > 0)
        raise NoIntervalsError(f"{', '.join(map(str, paths))}: no usable near-steady interval (an interval "
                               f"needs {MIN_S:.0f} s and {TARGET_CYCLES} nutation periods of quiet data; left out: "
                               f"{detail or 'everything'})")
    return passes, db, body


class NoIntervalsError(ValueError):
    """No part of the recordings qualifies as a near-steady interval (the message says why)."""


def model_effects(cal, db: list[IntervalData], body: Body, effects: list[str]) -> dict:
    """The declared registry effects in the joint Eq. 20 fit over the calibration's iterated
    intervals: their coefficients per sensor with standard errors, the residual spread with them."""
    chosen = [(iv, s) for iv, s in zip(db, cal.solutions) if s.iterated and np.all(np.isfinite(iv.temperature_degC))]
    usable = [e for e in effects if er.has_interval_regressor(e)]
    out: dict = {"declared": effects, "without_interval_regressor": [e for e in effects if e not in usable]}
    if not usable or len(chosen) < 3:
        return out
    ivs, sols = [c[0] for c in chosen], [c[1] for c in chosen]
    f0 = global_fit.fit(ivs, body)
    f, not_carried = er.fit_carried(usable, ivs, sols, body, f0)
    out["residual_std_m_s2"] = {"without": f0.residual_std_m_s2, "with": f.residual_std_m_s2}
    if not_carried:
        out["not_carried"] = not_carried
    out["residual_std_per_accel_m_s2"] = {"without": dict(zip(body.accel_names, f0.residual_std_per_accel_m_s2.tolist())),
                                          "with": dict(zip(body.accel_names, f.residual_std_per_accel_m_s2.tolist()))}
    for e in (e for e in usable if e not in not_carried):
        if e in f.gyro_keys:
            j, names = f.gyro_keys.index(e), list(body.gyro.names)
            c, se = f.gyro_coefficients[j], f.gyro_stderr[j]
        else:
            j, names = list(f.keys).index(e), list(body.accel_names)
            c, se = f.coefficients[:, j], f.stderr[:, j]
        out[e] = {n: {"value": float(v), "stderr": float(s)} for n, v, s in zip(names, c, se)}
    return out


CONSIDERED = ("accel_misalignment", "accel_misalignment_2")  # a real unit's tilts (sim/hardware.py, docs/method.md)


def considered_tilts(layout) -> dict[str, float]:
    """The sensitive axes' tilts and their prior 1-sigma, rad, from the model file (default: the
    built-in filter's): the Eq. 20 fit does not estimate them (on interval means a tilt and a scale
    are one regressor for a Y sensor) but carries their size in its standard errors."""
    return {n: float(layout.initial_sigma[layout.slices[f"accel_term.{n}"]][0])
            for n in CONSIDERED if layout.has(f"accel_term.{n}")}


def batch(paths: list[str | Path], body: Body | None = None, progress: Callable[[str], None] | None = None,
          model: str | Path | None = None) -> dict:
    """The paper's batch calibration over one or more recordings; returns the results dictionary.

    model: an EKF model file (e.g. the one diagnose writes); its registry effects join the joint
    Eq. 20 fit and are reported under model_effects.
    """
    say = progress or (lambda _s: None)
    passes, db, body = database(paths, body, say)
    return calibrated(passes, db, body, [str(p) for p in paths], say, model)


def calibrated(passes: list[PassData], db: list[IntervalData], body: Body, sources: list[str],
               say: Callable[[str], None] = lambda _s: None, model: str | Path | None = None) -> dict:
    """The batch calibration of these passes' intervals (from database or database_of); the results dictionary."""
    say(f"{len(db)} intervals; calibrating (Eq. 18, Eq. 20)")
    fm = load_model(body, model)  # the same validation as the EKF's: one reader of model files
    cal = calibrate(db, body, consider=considered_tilts(fm.layout))
    declared_effects, known_torque = [], []
    if model is not None:
        declared_effects = [t for t in (*fm.layout.accel_terms, *fm.layout.state_terms) if t in REGISTRY]
        known_torque = [n for n, _v in fm.known_torque]
    names = body.accel_names
    iterated = np.array([s.iterated for s in cal.solutions])

    say("inertia and torque (Eqs. 9-15)")

    Q0 = principal_axes(body.preflight_inertia_kg_m2).axes
    C = body.preflight_major_moment_kg_m2
    estimates, checks = [], []
    for iv, sol in zip(db, cal.solutions):
        coef = iv.fit.coefficients.copy()
        coef[:, 0] += sol.rate_correction_rad_s  # the accelerometer-iterated rate (Eq. 18), not the raw gyro
        est = identification.identify_with_noise(coef, iv.fit.coefficient_covariance(), iv.fit.nutation_rate_rad_s, Q0, C)
        estimates.append(est)
        if est.converged:
            dw = sol.rate_correction_rad_s
            t = iv.t0_s + np.arange(0.0, iv.t1_s - iv.t0_s, 1.0 / body.sample_rate_hz)
            checks.append(identification.check_by_integration(est, lambda ts: iv.fit.rates(ts) + dw, t))
        else:
            checks.append(None)
    groups = []
    for g in _groups(db):
        agg = identification.aggregate([estimates[j] for j in g], [db[j].nutation_magnitude_rad_s for j in g])
        agg.update({"interval_indices": [db[j].index for j in g], "source": db[g[0]].source,
                    "start_s": db[g[0]].t0_s, "end_s": db[g[-1]].t1_s,
                    "spin_rad_s": float(np.mean([np.linalg.norm(db[j].fit.mean_rate()) for j in g])),
                    "hpt_bar": float(np.mean([db[j].hpt_bar for j in g])),
                    "integration_rms_rad_s": float(np.mean([checks[j] for j in g if checks[j] is not None]))
                    if any(checks[j] is not None for j in g) else None})
        groups.append(agg)

    say("leak force and torque, gyro check")
    leak_out: dict = {"from_hpt_coefficients": leak.force_from_hpt(cal.fit, body) if cal.fit else {},
                      "tank_openings": []}
    J_best = next((np.array(g["J_kg_m2"]) for g in sorted(groups, key=lambda g: -g["intervals"])
                   if g["intervals"]), body.preflight_inertia_kg_m2)
    for pd in passes:
        for e in pd.events:
            if e.kind == "tank_open":
                item = {"tank": e.name, "t_s": e.t_s, "source": pd.source}
                if cal.fit:
                    item["jump"] = leak.jump_at_opening(db, cal.fit, body, e.t_s, pd.source)
                item["torque"] = leak.torque_at_opening(db, J_best, e.t_s, pd.source)
                leak_out["tank_openings"].append(item)
    # The torque about the spin axis per interval against the torque law: the leak's torque per bar,
    # and the torque effects the model file declares ([known_torque]), each re-estimated here.
    st = spin_torque.spin_torques(db, body.preflight_inertia_kg_m2, body.sample_rate_hz)
    cols = spin_torque.base_columns(db)
    onset = spin_torque.leak_onset(passes, db)
    for name in known_torque:
        cols[name] = torque_column(name, st, onset)
    leak_out["spin_torque_law"] = {**spin_torque.law_summary(spin_torque.fit_law(st, cols)), "leak_onset_s": onset,
                                   "declared": list(known_torque), "frame": "about each interval's spin axis"}
    gyro = _gyro_checks(passes, {iv.index: sol for iv, sol in zip(db, cal.solutions)})

    # The spread the noise alone would leave: an interval mean of white noise (the 30 Hz output
    # noise undone by the low-pass's noise gain, at unit DC gain) through Eq. 18's projection.

    a0 = body.accelerometers[0]
    white = body.stack("noise_m_s2") / lowpass_noise_gain(a0.lowpass_hz, body.sample_rate_hz, a0.lowpass_order)
    floor_terms = []
    for iv, sol in zip(db, cal.solutions):
        P = residual_projector(sol.jacobian_m_s2)
        if P is not None:
            var = white ** 2 / ((iv.t1_s - iv.t0_s) * body.sample_rate_hz)
            floor_terms.append(np.diag(P @ np.diag(var) @ P))
    floor = np.sqrt(np.mean(floor_terms, axis=0)) if floor_terms else np.full(len(names), np.nan)
    accel = {}
    for m, n in enumerate(names):
        accel[n] = {
            "std_before_m_s2": {"iterated": float(cal.std_history[0]["iterated"][m]),
                                "all": float(cal.std_history[0]["all"][m])},
            "std_after_m_s2": {"iterated": float(cal.std_history[-1]["iterated"][m]),
                               "all": float(cal.std_history[-1]["all"][m])},
            "std_noise_floor_m_s2": float(floor[m]),
            "coefficients": {k: {"value": float(cal.coefficients[m, i]), "stderr": float(cal.stderr[m, i]),
                                 "determined": bool(np.isfinite(cal.stderr[m, i]))}
                             for i, k in enumerate(TERM_KEYS)},
        }
    rows = []
    for iv, sol, est, chk, r0 in zip(db, cal.solutions, estimates, checks, cal.residuals_before):
        r = iv.row()
        r["rate_fit"] = {"t0_s": iv.fit.t0_s, "duration_s": iv.fit.duration_s,
                         "nutation_rate_rad_s": iv.fit.nutation_rate_rad_s, "a_per_s": iv.fit.a_per_s,
                         "coefficients": iv.fit.coefficients.tolist(), "columns": ["const", "u", "cos", "sin"],
                         "residual_rms_rad_s": iv.fit.residual_rms_rad_s.tolist()}
        r.update({"iterated": sol.iterated, "eq18_iterations": sol.iterations, "eq18_note": sol.reason,
                  "cm_m": sol.cm_m.tolist(), "rate_correction_rad_s": sol.rate_correction_rad_s.tolist(),
                  "residual_m_s2": dict(zip(names, sol.residual_m_s2.tolist())),
                  "residual_before_m_s2": dict(zip(names, r0.tolist())),
                  "singular_values": sol.singular_values.tolist(),
                  "inertia": {"converged": est.converged, "iterations": est.iterations, "r": est.r, "s": est.s,
                              "J_kg_m2": est.J_kg_m2.tolist() if est.converged else None,
                              "principal_moments_kg_m2": est.moments_kg_m2.tolist() if est.converged else None,
                              "torque_principal_N_m": est.torque_principal_N_m.tolist() if est.converged else None,
                              "principal_moments_sigma_kg_m2": None if est.formal_moments_sigma_kg_m2 is None
                              else est.formal_moments_sigma_kg_m2.tolist(),
                              "noise_bias_removed_kg_m2": None if est.bias_corrected_kg_m2 is None
                              else est.bias_corrected_kg_m2.tolist(),
                              "integration_rms_rad_s": chk, "note": est.reason}})
        if cal.fit is not None:
            # The batch's own rate and c.m. per interval, with standard errors: the gyro mean less the
            # fitted gyro bias, and the fitted c.m. curve at this interval's spin.
            w = iv.fit.mean_rate()
            spin = float(np.linalg.norm(w))
            n = max((iv.t1_s - iv.t0_s) * body.sample_rate_hz, 1.0)
            r["rate_rad_s"] = (w - cal.fit.gyro_bias_rad_s).tolist()
            r["rate_sigma_rad_s"] = np.sqrt(cal.fit.gyro_bias_stderr_rad_s ** 2
                                            + iv.fit.residual_rms_rad_s ** 2 / n).tolist()
            r["cm_curve_m"] = cal.fit.cm_at(spin).tolist()
            r["cm_curve_sigma_m"] = cal.fit.cm_sigma_at(spin).tolist()
        rows.append(r)
    f = cal.fit
    extra_out = {"model_effects": model_effects(cal, db, body, declared_effects)} if model is not None else {}
    # The paper's Fig. 9 for the report: one interval's fitted rates against Euler's equations
    # integrated with its identified tensor and torque (the middle one of those identified).
    plots: dict = {}
    identified = [j for j, est in enumerate(estimates) if est.converged]
    if identified:
        j = identified[len(identified) // 2]
        iv, est = db[j], estimates[j]
        t = iv.fit.t0_s + np.arange(0.0, iv.fit.duration_s, 1 / 30)
        w = iv.fit.rates(t) + cal.solutions[j].rate_correction_rad_s
        tau = principal_axes(est.J_kg_m2).axes @ est.torque_principal_N_m
        plots["rate_fit_check"] = {"interval": iv.index, "t_s": t, "fit_rad_s": w,
                                   "integrated_rad_s": identification.integrate(est.J_kg_m2, tau, w[0], len(t) - 1, 1 / 30)}
    return {
        **extra_out,
        "sources": list(sources),
        "body": body.name, "geometry_assumed": body.geometry_assumed,
        "preprocessing": [{"source": pd.source, "start_s": pd.start_s, "end_s": pd.end_s, **pd.preprocess.to_dict(),
                           "excluded_s": pd.excluded_s, "intervals": len(pd.intervals)} for pd in passes],
        "intervals": rows,
        "counts": {"intervals": len(db), "iterated": int(iterated.sum()), "corrections": cal.corrections},
        "notes": ([] if cal.fit is not None else [
            "Eq. 20 was not determined: its joint fit needs intervals at several spin rates (one rate "
            "cannot separate bias, scale factor and c.m.); the coefficients are reported as 0 with no "
            "standard error, and Table 2 equals Table 1"]),
        "accelerometers": accel,
        "eq20_fit": None if f is None else {
            "gyro_bias_rad_s": f.gyro_bias_rad_s.tolist(), "gyro_bias_stderr_rad_s": f.gyro_bias_stderr_rad_s.tolist(),
            "cm_zero_spin_m": f.cm_zero_spin_m.tolist(), "cm_zero_spin_stderr_m": f.cm_stderr_m.tolist(),
            "cm_spin_shift_m_per_rad2_s2": f.cm_spin_shift_m_per_rad2_s2.tolist(),
            "residual_std_per_accel_m_s2": f.residual_std_per_accel_m_s2.tolist(),
            "residual_std_m_s2": f.residual_std_m_s2, "intervals": f.intervals, "rank": f.rank,
            "parameters": f.parameters, "iterations": f.iterations,
            "condition": float(f.singular_values[0] / f.singular_values[f.rank - 1])},
        "candidates": cal.candidates,
        "inertia": {"C_fixed_kg_m2": C, "groups": groups},
        "leak": leak_out,
        "gyro_check": gyro,
        "_plots": plots,  # the report's figures' data, never written to the JSON
    }
