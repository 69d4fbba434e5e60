"""Eq. 18: the c.m. location and the rate correction from the six accelerometers of one interval.

The interval's mean accelerometer outputs are matched to the mean of Eq. 16 over the fitted rate
history (Eq. 5's form; its nutation modulation enters the mean at (3e-3/0.16)^2 of the signal,
so it is evaluated rather than dropped) with a constant rate correction dOmega and the c.m. d_C:
linearised, a_mean - q = [-C_M  S{W}^2] [dOmega; dd] (Eq. 18, here in the specific-force sign),
solved by least squares with the singular directions dropped: the c.m. along the rate vector
(exactly zero singular value) stays at its prior. Iterated to convergence; at near-zero spin
the correction is not small and the interval is flagged "not iterated".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import kinematics
from ..model.euler_fit import RateFit

RCOND = 1e-6  # singular values below this fraction of the largest are dropped
MAX_ITERATIONS = 10
MIN_SPIN_RAD_S = 0.03  # below: the iteration is not attempted (the paper: it fails near zero spin)
MAX_RATE_STEP_RAD_S = 5e-3
MAX_CM_STEP_M = 0.05


@dataclass
class CmRateSolution:
    """One interval's Eq. 18 solution."""

    iterated: bool
    iterations: int
    rate_correction_rad_s: np.ndarray  # dOmega, tank axes
    cm_m: np.ndarray  # d_C, tank axes
    predicted_m_s2: np.ndarray  # a_p (M,), the mean reading of Eq. 16 at the solution
    residual_m_s2: np.ndarray  # measured mean - a_p (M,)
    singular_values: np.ndarray  # of the 6x6 Jacobian at the solution
    reason: str = ""
    jacobian_m_s2: np.ndarray | None = None  # (M, 5): the resolvable columns [dOmega, dd across the rate]


def mean_readings(S: np.ndarray, R: np.ndarray, cm_m: np.ndarray, rates: np.ndarray, rate_dots: np.ndarray,
                  rate_correction: np.ndarray) -> np.ndarray:
    """Eq. 16 averaged over the sampled rate history (M,), m/s^2."""
    return kinematics.readings(S, R, cm_m, rates + rate_correction, rate_dots).mean(axis=0)


def jacobian(S, R, cm, rates, rate_dots, dw, h_rate=1e-6, h_cm=1e-5) -> np.ndarray:
    """d(mean reading)/d[dOmega, d_C] (M, 6) by central differences (Eq. 16 is quadratic: exact)."""
    cols = []
    for k in range(3):
        e = np.eye(3)[k]
        cols.append((mean_readings(S, R, cm, rates, rate_dots, dw + h_rate * e)
                     - mean_readings(S, R, cm, rates, rate_dots, dw - h_rate * e)) / (2 * h_rate))
    for k in range(3):
        e = np.eye(3)[k]
        cols.append((mean_readings(S, R, cm + h_cm * e, rates, rate_dots, dw)
                     - mean_readings(S, R, cm - h_cm * e, rates, rate_dots, dw)) / (2 * h_cm))
    return np.column_stack(cols)


def solve(measured_m_s2: np.ndarray, fit: RateFit, t_s: np.ndarray, S: np.ndarray, R: np.ndarray,
          cm_prior_m: np.ndarray, rate_correction0: np.ndarray | None = None) -> CmRateSolution:
    """Eq. 18 for one interval: measured mean outputs (M,) against the fitted rates at times t_s."""
    ts = np.asarray(t_s, float)  # the fitted history is smooth: 3 Hz sample times suffice
    rates, rate_dots = fit.rates(ts), fit.rate_dots(ts)
    dw = np.zeros(3) if rate_correction0 is None else rate_correction0.copy()
    cm = np.asarray(cm_prior_m, float).copy()
    spin = float(np.linalg.norm(rates.mean(axis=0)))
    if spin < MIN_SPIN_RAD_S:
        q = mean_readings(S, R, cm, rates, rate_dots, dw)
        H = jacobian(S, R, cm, rates, rate_dots, dw)
        return CmRateSolution(False, 0, dw, cm, q, measured_m_s2 - q, np.linalg.svd(H, compute_uv=False),
                              f"spin {spin:.3f} rad/s is below {MIN_SPIN_RAD_S}")
    reason = ""
    iterated = False
    it = 0
    # The c.m. along the rate vector is not observable (a zero singular value of Eq. 18): solve for
    # the two components across it, so that the along-rate component stays at its prior.
    w_hat = rates.mean(axis=0) / spin
    basis = np.linalg.svd(np.eye(3) - np.outer(w_hat, w_hat))[0][:, :2]
    for it in range(1, MAX_ITERATIONS + 1):
        q = mean_readings(S, R, cm, rates, rate_dots, dw)
        H = jacobian(S, R, cm, rates, rate_dots, dw)
        Hr = np.column_stack([H[:, :3], H[:, 3:] @ basis])
        x, *_ = np.linalg.lstsq(Hr, measured_m_s2 - q, rcond=RCOND)
        step = np.concatenate([x[:3], basis @ x[3:]])
        if np.abs(step[:3]).max() > MAX_RATE_STEP_RAD_S or np.abs(step[3:]).max() > MAX_CM_STEP_M:
            reason = "the correction is not small (the iteration does not converge)"
            dw = np.zeros(3) if rate_correction0 is None else rate_correction0.copy()
            cm = np.asarray(cm_prior_m, float).copy()
            break
        dw += step[:3]
        cm += step[3:]
        if np.abs(step[:3]).max() < 1e-10 and np.abs(step[3:]).max() < 1e-8:
            iterated = True
            break
    else:
        iterated = True  # quadratic model: the last steps are at round-off even if above the bound
    q = mean_readings(S, R, cm, rates, rate_dots, dw)
    H = jacobian(S, R, cm, rates, rate_dots, dw)
    Hr = np.column_stack([H[:, :3], H[:, 3:] @ basis])
    return CmRateSolution(iterated, it, dw, cm, q, measured_m_s2 - q, np.linalg.svd(H, compute_uv=False), reason,
                          Hr if iterated else None)
