"""The calibration loop: Eq. 18 per interval, Eq. 20 over all intervals, corrections applied, repeat.

The paper: "the updated bias and scale factor values are used to correct the accelerometer data
in the database and then the whole procedure is repeated ... no further improvement was achieved
after three (sometimes two) consecutive updates". Here each Eq. 20 step is the joint fit of
`global_fit` (see there why the per-accelerometer regression of residuals cannot recover the
coefficients), over the intervals where Eq. 18 converged; then Eq. 18 is solved again per
interval with the corrected outputs. Table 1 is the residual spread before any Eq. 20 correction,
Table 2 after the last; "iterated" counts the intervals where Eq. 18 converged, "all" every
interval (the others keep the prior c.m. and the gyro rate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config.body import Body
from ..model.error_model import TERM_KEYS
from . import cm_rate, global_fit, regression
from .database import IntervalData
from .effect_regressors import regressor

MAX_CORRECTIONS = 4
IMPROVEMENT = 0.01  # stop when the residual spread improves by less than 1 %


@dataclass
class CalibrationResult:
    """Per-interval solutions, the Eq. 20 coefficients and the residual spreads before and after."""

    solutions: list[cm_rate.CmRateSolution]
    fit: global_fit.GlobalFit | None
    coefficients: np.ndarray  # (M, 5) Eq. 20 corrections, TERM_KEYS order
    stderr: np.ndarray  # (M, 5)
    std_history: list[dict] = field(default_factory=list)  # per round: {"iterated", "all"} (M,)
    corrections: int = 0
    candidates: dict = field(default_factory=dict)
    residuals_before: np.ndarray | None = None  # (J, M), Table 1's residuals (after: in solutions)
    gyro_bias_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))


def spreads(res: np.ndarray, iterated: np.ndarray) -> dict:
    """Standard deviation of the residuals per accelerometer: iterated intervals and all."""
    return {"iterated": np.std(res[iterated], axis=0) if iterated.sum() > 1 else np.full(res.shape[1], np.nan),
            "all": np.std(res, axis=0)}


def error_hat(iv: IntervalData, corr: np.ndarray, a_p: np.ndarray) -> np.ndarray:
    """Eq. 20 with coefficients corr (M, 5) for one interval (M,), m/s^2."""
    X = regression.eq20_design(iv.temperature_degC[None, :], np.array([iv.box_temperature_degC]),
                               np.array([iv.hpt_bar]), a_p[None, :])[0]
    return np.einsum("mk,mk->m", np.nan_to_num(X), corr)


def solve_intervals(db: list[IntervalData], body: Body, corr: np.ndarray, gyro_bias: np.ndarray,
                    prev: list | None = None) -> list[cm_rate.CmRateSolution]:
    """Eq. 18 for every interval, with the outputs corrected by Eq. 20 (a_p from the last round)."""
    S, R = body.stack("direction"), body.stack("position_m")
    out = []
    # a_p enters only the scale term: with a scale correction one refinement of a_p is plenty.
    passes = 2 if np.any(corr[:, TERM_KEYS.index("scale")]) else 1
    for j, iv in enumerate(db):
        a_p = prev[j].predicted_m_s2 if prev else np.zeros(body.n_accel)
        for _ in range(passes):
            sol = cm_rate.solve(iv.accel_mean_m_s2 - error_hat(iv, corr, a_p), iv.fit, iv.t_s, S, R,
                                body.cm_predicted_m, rate_correction0=-gyro_bias)
            a_p = sol.predicted_m_s2
        out.append(sol)
    return out


def _usable(db: list[IntervalData]) -> list[bool]:
    return [bool(np.all(np.isfinite(iv.temperature_degC)) and np.isfinite(iv.box_temperature_degC)
                 and np.isfinite(iv.hpt_bar)) for iv in db]


def calibrate(db: list[IntervalData], body: Body, terms: tuple[str, ...] = TERM_KEYS,
              consider: dict[str, float] | None = None) -> CalibrationResult:
    """Run the loop over the interval database until the residual spread stops improving.

    consider: accelerometer effects the fit does not estimate but whose coefficients are known to
    their prior 1-sigma (a real unit's tilts: the model file's priors); their effect on the
    estimates joins the standard errors (GlobalFit.considered), not the estimates."""
    if not db:
        raise ValueError("no usable interval: nothing to calibrate")
    m = body.n_accel
    use = [TERM_KEYS.index(k) for k in terms]
    corr = np.zeros((m, len(TERM_KEYS)))
    stderr = np.full((m, len(TERM_KEYS)), np.nan)
    bias_g = np.zeros(3)
    sols = solve_intervals(db, body, corr, bias_g)
    res = np.array([s.residual_m_s2 for s in sols])
    iterated = np.array([s.iterated for s in sols])
    history = [spreads(res, iterated)]
    before = res.copy()
    gf = None
    n_corr = 0
    has_hk = _usable(db)
    for n_corr in range(1, MAX_CORRECTIONS + 1):
        chosen = [iv for iv, s, ok in zip(db, sols, has_hk) if s.iterated and ok]
        try:
            trial_fit = global_fit.fit(chosen, body, keys=terms)
        except ValueError:
            n_corr -= 1
            break
        trial = np.zeros_like(corr)
        trial[:, use] = trial_fit.coefficients
        new_sols = solve_intervals(db, body, trial, trial_fit.gyro_bias_rad_s, sols)
        new_res = np.array([s.residual_m_s2 for s in new_sols])
        new_iter = np.array([s.iterated for s in new_sols])
        spread = spreads(new_res, new_iter)
        if new_iter.sum() < 0.9 * iterated.sum() or not np.isfinite(np.nanmean(spread["iterated"])):
            n_corr -= 1  # the corrections break Eq. 18 elsewhere: the data do not determine them
            break
        gain = 1 - np.nanmean(spread["iterated"]) / np.nanmean(history[-1]["iterated"])
        if gain < 0:
            n_corr -= 1
            break
        fitted_on = (chosen, [s for s, ok in zip(sols, has_hk) if s.iterated and ok])
        gf, corr, sols, res, iterated, bias_g = trial_fit, trial, new_sols, new_res, new_iter, trial_fit.gyro_bias_rad_s
        stderr[:, use] = trial_fit.stderr
        history.append(spread)
        if abs(gain) < IMPROVEMENT:
            break
    if gf is not None and consider:
        ivs, ss = fitted_on
        regs = {name: (regressor(name, ivs, ss, body, gf), sig) for name, sig in consider.items()}
        gf = gf.considered({k: v for k, v in regs.items() if v[0] is not None})
        stderr[:, use] = gf.stderr
    candidates = {}
    chosen = [iv for iv, s, ok in zip(db, sols, has_hk) if s.iterated and ok]
    if gf is not None and len(chosen) >= 3:
        for name, values in {
            "bus_voltage_V": np.repeat(np.array([[iv.bus_voltage_V] for iv in chosen]), m, axis=1),
            "temperature_rate_degC_s": np.array([iv.temperature_rate_degC_s for iv in chosen]),
        }.items():
            try:
                f = global_fit.fit(chosen, body, extra={name: values}, keys=terms)
            except ValueError:
                continue
            t = f.coefficients[:, -1] / f.stderr[:, -1]
            candidates[name] = {"value": f.coefficients[:, -1].tolist(), "stderr": f.stderr[:, -1].tolist(),
                                "t": t.tolist(), "relevant": bool(np.any(np.abs(t) > regression.RELEVANT_T)),
                                "residual_std_m_s2": f.residual_std_m_s2}
    return CalibrationResult(sols, gf, corr, stderr, history, n_corr, candidates, before, bias_g)
