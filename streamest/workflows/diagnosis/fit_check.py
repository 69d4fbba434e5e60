"""The EKF runs a diagnosis compares, and the one rule for "fits worse": a model change is kept only if it does not.

A model file is judged by replaying the pass with it: the mean NIS and the innovations' rms per
sensor (over every update offered, gated ones too). worse() says why one fits worse than another;
every acceptance step (verify.py) asks it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...ekf.output import summary
from ...ekf.replay import replay
from ...telemetry.mcap_io import Recording

UNEXPLAINED_NIS = 3.0  # a sensor's mean NIS above this after the loop is a misfit nothing found explains


def ekf_run(path: str, model) -> tuple[object, dict]:
    """(the EKF run, its summary for before/after) with a model file; (None, {"diverged": why}) if it diverges."""
    try:
        run = replay(path, model)
    except FloatingPointError as exc:
        return None, {"diverged": str(exc)}
    s = summary(run, Recording(path))
    return run, {"nis": s["nis"], "innovation_rms": s["innovation_rms"], "final": s["final"],
                 **({"truth_check": s["truth_check"]} if "truth_check" in s else {})}


def estimates(path: str, model) -> dict:
    """The EKF's summary with its final estimates (inertia, c.m., rotor) for the before/after table;
    {"diverged": reason} where the filter with this model loses the data."""
    try:
        s = summary(replay(path, model), Recording(path))
    except FloatingPointError as exc:
        return {"diverged": str(exc), "model": str(model) if model else "built-in"}
    keep = ("cm_m", "inertia_ratios", "inertia_axes_rad", "rotor_momentum_kg_m2", "accel_bias_m_s2", "gyro_bias_rad_s")
    return {"nis": s["nis"], "innovation_rms": s["innovation_rms"],
            "innovation_rms_offered": s["innovation_rms_offered"], "rejected": s["rejected"],
            "accepted": s["accepted"], "final": {k: v for k, v in s["final"].items() if k in keep},
            "model": str(model) if model else "built-in", "window_s": s.get("window_s")}


def ekf_summary(path, model) -> dict:
    """A replay's NIS, innovation rms and largest |z| per state group against the truth (diagnose's `ekf` form)."""
    run = replay(path, model)
    s = summary(run, Recording(path))
    out = {"nis": s["nis"], "innovation_rms": s["innovation_rms"], "model": str(model) if model else "built-in"}
    if "truth_check" in s:
        out["truth_check_max_abs_z"] = {k: max(abs(z) for z in v["z"]) for k, v in s["truth_check"].items()}
    return out


def summary_of(est: dict, model) -> dict:
    """ekf_summary's form from an ekf_run summary."""
    out = {"nis": est["nis"], "innovation_rms": est["innovation_rms"], "model": str(model) if model else "built-in"}
    if "truth_check" in est:
        out["truth_check_max_abs_z"] = {k: max(abs(z) for z in v["z"]) for k, v in est["truth_check"].items()}
    return out


def mean_nis(e: dict) -> float:
    """The mean over the sensors of a replay's NIS (inf where the filter diverged)."""
    return float(np.mean(list(e["nis"].values()))) if "nis" in e else float("inf")


def worse(after: dict, before: dict, nis_tol: float = 0.0, rms_tol: float = 0.0) -> str:
    """Why the model after fits worse than the one before ("" if it does not): it diverges, its mean
    NIS is higher (by more than nis_tol), or its innovations are larger (the geometric mean of the
    sensors' rms over every update offered, gated ones too, by more than the fraction rms_tol: the
    accepted ones alone reward a model that gets its worst innovations gated out). Estimates
    without innovation_rms_offered are compared on the accepted rms: the tracer's (ekf_run),
    whose tolerances were set on it."""
    if "diverged" in after:
        return f"the filter with it diverges ({after['diverged']})"
    if "diverged" in before:
        return ""
    if mean_nis(after) > mean_nis(before) + nis_tol:
        return f"it raises the mean NIS from {mean_nis(before):.2f} to {mean_nis(after):.2f}"
    lr = lambda e: float(np.mean(np.log([max(v, 1e-300) for v in e.get("innovation_rms_offered", e["innovation_rms"]).values()])))  # noqa: E731
    if lr(after) > lr(before) + np.log1p(rms_tol):
        return f"it raises the innovations (rms x {np.exp(lr(after) - lr(before)):.3f})"
    return ""


def unexplained_nis(e: dict) -> list[dict]:
    """The sensors whose NIS stays above UNEXPLAINED_NIS with the final model: misfits no candidate explains."""
    if "diverged" in e:
        return [{"channel": "all", "signature": f"the filter diverges: {e['diverged']}"}]
    return [{"channel": n, "nis": v, "innovation_rms": e["innovation_rms"][n],
             "signature": f"NIS {v:.1f} (consistent: 1), innovation rms {e['innovation_rms'][n]:.4g}"}
            for n, v in e["nis"].items() if v > UNEXPLAINED_NIS]


def _flat(final: dict) -> dict[str, tuple[float, float]]:
    """state element -> (value, sigma) from a summary's final estimates."""
    out = {}
    for block, d in final.items():
        if isinstance(d, dict) and "value" in d and "sigma" in d:
            v, s = np.atleast_1d(d["value"]), np.atleast_1d(d["sigma"])
            for i in range(len(v)):
                out[f"{block}[{i}]" if len(v) > 1 else block] = (float(v[i]), float(s[i]))
        elif isinstance(d, dict):
            for k, e in d.items():
                if isinstance(e, dict) and "value" in e and "sigma" in e and np.isscalar(e["value"]):
                    out[f"{block}.{k}"] = (float(e["value"]), float(e["sigma"]))
    return out


def moved(before: dict, after: dict, threshold_sigma: float = 1.0) -> dict:
    """The estimates that moved by more than threshold_sigma of their sigma after, between two summaries."""
    b, a = _flat(before.get("final", {})), _flat(after.get("final", {}))
    out = {}
    for k in sorted(set(a) & set(b)):
        vb, (va, sa) = b[k][0], a[k]
        if sa > 0 and abs(va - vb) > threshold_sigma * sa:
            out[k] = {"before": vb, "after": va, "sigma_after": sa, "shift_sigma": (va - vb) / sa}
    return out


def model_label(model: str | Path | None) -> str:
    """How a model file is named in before/after."""
    return str(model) if model else "built-in"
