"""Inertia acquisition: the paper's Eqs. 9-15 on the first quiet stretch of gyro data, causally.

The EKF linearises the nutation about its current inertia. From the preflight tensor the
transverse axes may be far off (case 1's J_mean is 14 deg from it about e3, with A and B only
5 % apart), and from there the filter does not find them: it settles where a transverse torque
and a tilted e3 explain the gyros together, confidently wrong (NEES 70 per degree of freedom on
`steady`). So, once the filter has seen `seconds` of gyro data without a firing, the interval
method's rate fit and Eqs. 9-15 (model.euler_fit, model.identification: the one
implementation) give A/C, B/C, the axes and the torque from that stretch, and the filter's
inertia and torque restart from them with the model file's acquisition sigmas and no
correlation: a re-initialisation from past data only (the smoother treats it as a transition
with zero rows for those states).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config.body import Body
from ..model import euler_fit, identification
from ..model.inertia import principal_axes


@dataclass
class Acquisition:
    """The gyro block means gathered so far, and the result once done."""

    t_s: list = field(default_factory=list)
    rate_rad_s: list = field(default_factory=list)
    done: bool = False
    result: dict | None = None

    def duration_s(self) -> float:
        """Span of the gathered stretch, s."""
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0


def gather(acq: Acquisition, t_s: np.ndarray, rate_rad_s: np.ndarray, quiet: np.ndarray, seconds: float) -> int | None:
    """Add quiet blocks (a firing or a gap clears the stretch); the block index at which it is complete."""
    for j in range(len(t_s)):
        if not quiet[j] or (acq.t_s and t_s[j] - acq.t_s[-1] > 2.0):
            acq.t_s.clear()
            acq.rate_rad_s.clear()
            if not quiet[j]:
                continue
        acq.t_s.append(float(t_s[j]))
        acq.rate_rad_s.append(rate_rad_s[j])
        if acq.duration_s() >= seconds:
            return j
    return None


def identify(acq: Acquisition, body: Body, Q0: np.ndarray, gyro_bias_rad_s: np.ndarray
             ) -> tuple[identification.InertiaEstimate | None, str]:
    """Eqs. 9-15 on the gathered stretch: (InertiaEstimate or None, reason)."""
    t = np.asarray(acq.t_s)
    w = np.asarray(acq.rate_rad_s) - gyro_bias_rad_s
    C = body.preflight_major_moment_kg_m2
    p0 = principal_axes(body.preflight_inertia_kg_m2)
    A, B = p0.moments_kg_m2[:2]
    spin = float(np.linalg.norm(w.mean(axis=0)))
    guess = spin * np.sqrt((C - A) * (C - B) / (A * B))
    try:
        fit = euler_fit.fit_interval(t, w, Q0, guess)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return None, f"rate fit failed: {exc}"
    est = identification.identify(fit.coefficients, fit.nutation_rate_rad_s, Q0, C)
    if not est.converged:
        return None, est.reason
    return est, ""


def axes_rotation(Q0: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The rotation vector theta with Q = Q0 R(theta), columns matched in sign to Q0."""
    Q = Q.copy()
    for j in range(3):
        if Q[:, j] @ Q0[:, j] < 0:
            Q[:, j] *= -1
    if np.linalg.det(Q) * np.linalg.det(Q0) < 0:
        Q[:, 0] *= -1
    R = Q0.T @ Q
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    if angle < 1e-12:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(angle))
    return axis * angle
