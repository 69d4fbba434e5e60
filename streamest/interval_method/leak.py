"""Leak force and torque (the paper's "Leakage Force and Torque" section, Table 6).

Three estimates: (1) the force from the apparent HPT coefficients of Eq. 20 (the leak's specific
force at the c.m. is HPT times a constant vector, seen by every sensor along its direction);
(2) the force from the jump in the predicted-minus-measured accelerometer outputs at a tank
opening, from quadratic fits in time before (up to 5880 s) and after (up to 4500 s) the opening;
(3) the torque J (Omega'_mean after - Omega'_mean before) from the intervals next to the opening.
"""

from __future__ import annotations

import numpy as np

from ..config.body import Body
from ..model.error_model import TERM_KEYS
from . import cm_rate
from .database import IntervalData
from .global_fit import GlobalFit
from .regression import eq20_design

BEFORE_S, AFTER_S = 5880.0, 4500.0


def force_from_hpt(fit: GlobalFit, body: Body) -> dict:
    """Force per bar, N/bar, from the HPT coefficients: m * lstsq(S, D_pi)."""
    if "hpt" not in fit.keys:
        return {}
    k = fit.keys.index("hpt")
    S = body.stack("direction")
    D, se = fit.coefficients[:, k], fit.stderr[:, k]
    f, *_ = np.linalg.lstsq(S, D, rcond=None)
    cov = np.linalg.pinv(S.T @ np.diag(1 / se ** 2) @ S)
    return {"force_N_per_bar": (body.mass_kg * f).tolist(),
            "force_stderr_N_per_bar": (body.mass_kg * np.sqrt(np.diag(cov))).tolist()}


def model_residuals(db: list[IntervalData], fit: GlobalFit, body: Body, without: str = "hpt") -> np.ndarray:
    """Measured minus predicted interval means (J, M) under the global model, one Eq. 20 term left out."""
    S, R = body.stack("direction"), body.stack("position_m")
    keep = [i for i, k in enumerate(fit.keys) if k != without]
    out = []
    for iv in db:
        rates, rd = iv.fit.rates(iv.t_s), iv.fit.rate_dots(iv.t_s)
        w2 = float(np.sum(iv.fit.mean_rate() ** 2))
        q = cm_rate.mean_readings(S, R, fit.cm_at(np.sqrt(w2)), rates, rd, -fit.gyro_bias_rad_s)
        X = eq20_design(iv.temperature_degC[None], np.array([iv.box_temperature_degC]), np.array([iv.hpt_bar]),
                        q[None])[0][:, [TERM_KEYS.index(k) for k in fit.keys]]
        out.append(iv.accel_mean_m_s2 - q - np.einsum("mk,mk->m", X[:, keep], fit.coefficients[:, keep]))
    return np.array(out)


def jump_at_opening(db: list[IntervalData], fit: GlobalFit, body: Body, t_open_s: float, source: str) -> dict | None:
    """Table 6: the jump in the residuals at a tank opening, and the force it implies."""
    ivs = [iv for iv in db if iv.source == source]
    before = [iv for iv in ivs if t_open_s - BEFORE_S <= iv.t1_s <= t_open_s]
    after = [iv for iv in ivs if t_open_s <= iv.t0_s <= t_open_s + AFTER_S]
    if len(before) < 3 or len(after) < 3:
        return None
    rb, ra = model_residuals(before, fit, body), model_residuals(after, fit, body)
    tb = np.array([(iv.t0_s + iv.t1_s) / 2 for iv in before]) - t_open_s
    ta = np.array([(iv.t0_s + iv.t1_s) / 2 for iv in after]) - t_open_s
    deg_b, deg_a = min(2, len(before) - 1), min(2, len(after) - 1)
    jump = np.array([np.polyval(np.polyfit(ta, ra[:, m], deg_a), 0.0) - np.polyval(np.polyfit(tb, rb[:, m], deg_b), 0.0)
                     for m in range(body.n_accel)])
    S = body.stack("direction")
    f, *_ = np.linalg.lstsq(S, jump, rcond=None)
    force = body.mass_kg * f
    hpt_after = float(np.mean([iv.hpt_bar for iv in after[:2]]))
    return {"t_s": t_open_s, "source": source, "intervals_before": len(before), "intervals_after": len(after),
            "jump_m_s2": dict(zip(body.accel_names, jump.tolist())), "force_N": force.tolist(),
            "force_magnitude_N": float(np.linalg.norm(force)), "hpt_after_bar": hpt_after}


def torque_at_opening(db: list[IntervalData], J_kg_m2: np.ndarray, t_open_s: float, source: str) -> dict | None:
    """J (Omega'_mean after - Omega'_mean before), from the intervals next to the opening."""
    ivs = [iv for iv in db if iv.source == source]
    before = [iv for iv in ivs if iv.t1_s <= t_open_s]
    after = [iv for iv in ivs if iv.t0_s >= t_open_s]
    if not before or not after:
        return None
    b, a = before[-1], after[0]
    if t_open_s - b.t1_s > 1800 or a.t0_s - t_open_s > 1800:
        return None
    wd_b, wd_a = b.fit.mean_rate_dot(), a.fit.mean_rate_dot()
    return {"t_s": t_open_s, "rate_dot_before_rad_s2": wd_b.tolist(), "rate_dot_after_rad_s2": wd_a.tolist(),
            "rate_before_rad_s": b.fit.mean_rate().tolist(), "rate_after_rad_s": a.fit.mean_rate().tolist(),
            "torque_N_m": (J_kg_m2 @ (wd_a - wd_b)).tolist(), "frame": "tank axes"}
