"""Eq. 20 over all intervals at once, with the c.m. as a curve in the spin rate and one gyro bias.

Why not the paper's per-accelerometer regression of Eq. 18 residuals: each interval's Eq. 18
solution (rate and c.m. free) absorbs five of the six output combinations, so a residual shows
only the projection of an error on the sixth, and regressing those projections recovers a
fraction of each coefficient (on the simulated mission, six rounds of the paper's loop took the
X3 bias from 0 to 12e-6 of its true 100.7e-6); eliminating the per-interval unknowns exactly
leaves 30 coefficients against one residual per interval, which the data cannot separate
(standard errors of 1e-3 m/s^2). What separates them is what the paper states elsewhere: the
c.m. is a smooth function of the spin rate (its Fig. 7, "a curve with few parameters"), and the
rate correction is the gyro's error (its "Gyroscope Errors" finds no significant scale error).
So all iterated intervals are fitted together:

    a_mean_j = mean_t Eq16(Omega_fit(t) - b_gyro, d0 + D |Omega_j|^2) + X_j Delta      (Eq. 16, 20)

for b_gyro (3), d0 (3), D (3) and Delta (M x 5), by Gauss-Newton with a truncated SVD; the
standard errors come from the same normal matrix, so an unobservable combination shows up as a
large standard error instead of a confident wrong value. The leak's specific force at the c.m.
is proportional to HPT and has the same value for sensors of one direction: it appears in the
HPT coefficients (as the paper notes), which are therefore apparent coefficients.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..config.body import Body
from ..model.error_model import TERM_KEYS
from ..model.kinematics import cm_of_spin_many
from . import cm_rate, regression
from .database import IntervalData

MAX_ITERATIONS = 10
STEP_TOL = 1e-3  # converged: every step below this fraction of its standard error
RCOND = 1e-6  # relative; directions the data do not determine are left at zero


@dataclass
class GlobalFit:
    """The joint solution with its standard errors."""

    gyro_bias_rad_s: np.ndarray
    gyro_bias_stderr_rad_s: np.ndarray
    cm_zero_spin_m: np.ndarray
    cm_spin_shift_m_per_rad2_s2: np.ndarray
    cm_stderr_m: np.ndarray  # (3,) of d0
    coefficients: np.ndarray  # (M, K)
    stderr: np.ndarray  # (M, K)
    keys: tuple[str, ...]
    residual_std_m_s2: float
    residual_std_per_accel_m_s2: np.ndarray
    iterations: int
    rank: int
    parameters: int
    singular_values: np.ndarray
    intervals: int
    covariance: np.ndarray  # (9 + M K + 3 G)^2: [gyro bias, d0, D, coefficients (M, K) row-major, gyro extras]
    residuals_m_s2: np.ndarray  # (J, M) per interval and accelerometer, after the fit
    gyro_keys: tuple[str, ...] = ()
    gyro_coefficients: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (G, 3) per gyro axis
    gyro_stderr: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    gain: np.ndarray | None = None  # (parameters, J M): the estimates' change per change of the data (j-major rows)
    basis: np.ndarray | None = None  # (J M, rank) orthonormal: the fit's column space (what it can absorb), j-major rows

    def considered(self, regressors: dict[str, tuple[np.ndarray, float]]) -> "GlobalFit":
        """This fit with its covariance widened by effects it does not estimate (a Schmidt consider
        analysis): each an interval regressor (J, M) and its coefficient's prior 1-sigma, per sensor.

        The estimates are unchanged; what an effect of that size would move them by, through the
        fit's own gain, joins their covariance (issue 21: a Y sensor's tilt and its scale both grow
        as spin^2, so a tilt the fit does not carry lands in the scale, and now in its sigma too)."""
        if self.gain is None or not regressors:
            return self
        J, M = self.residuals_m_s2.shape
        cols = []
        for X, sig in regressors.values():
            for m in range(M):
                c = np.zeros(J * M)
                c[m::M] = np.asarray(X, float)[:, m] * sig
                cols.append(c)
        A = self.gain @ np.array(cols).T  # (parameters, effects x sensors), per prior sigma
        cov = self.covariance + A @ A.T
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        NA = 9 + self.coefficients.size
        return replace(self, covariance=cov, gyro_bias_stderr_rad_s=se[0:3], cm_stderr_m=se[3:6],
                       stderr=se[9:NA].reshape(self.coefficients.shape), gyro_stderr=se[NA:].reshape(-1, 3))

    def cm_at(self, spin_rad_s: float) -> np.ndarray:
        """The fitted c.m. curve at a rate magnitude, m, tank axes (kinematics.cm_of_spin)."""
        return cm_of_spin_many(self.cm_zero_spin_m, self.cm_spin_shift_m_per_rad2_s2, spin_rad_s ** 2)

    def cm_sigma_at(self, spin_rad_s: float) -> np.ndarray:
        """Standard error of the c.m. curve at a rate magnitude, m (d0 and D with their covariance)."""
        J = np.zeros((3, self.covariance.shape[0]))
        J[:, 3:6] = np.eye(3)
        J[:, 6:9] = np.eye(3) * spin_rad_s ** 2
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J, self.covariance, J), 0.0))


def fit(db: list[IntervalData], body: Body, extra: dict[str, np.ndarray] | None = None,
        keys: tuple[str, ...] = TERM_KEYS, extra_gyro: dict[str, np.ndarray] | None = None,
        init: GlobalFit | None = None, step_tol: float = STEP_TOL) -> GlobalFit:
    """Joint least squares over the intervals; `extra` adds candidate regressors (J, M) by name,
    `extra_gyro` gyro error regressors (J, 3): the rate correction becomes -b - sum_c k_c * x_c.

    Gauss-Newton, converged when every step is below step_tol of its standard error. It converges
    only linearly here (about 0.4 per iteration near the solution on a 6 h pass, along the gyro
    bias z and c.m. y; the Jacobian checks exact by finite differences, the cause is not pinned
    down), so a fit that differs from a known one by a term or two starts from it (init: the same
    parameters where the names match)."""
    if len(db) < 3:
        raise ValueError(f"the global Eq. 20 fit needs at least 3 iterated intervals, got {len(db)}")
    S, R = body.stack("direction"), body.stack("position_m")
    M = body.n_accel
    use = [TERM_KEYS.index(k) for k in keys]
    names = tuple(keys) + tuple(extra or {})
    K = len(names)
    gx = np.stack(list(extra_gyro.values()), axis=0) if extra_gyro else np.zeros((0, len(db), 3))  # (G, J, 3)
    NGY = 3 * gx.shape[0]
    NA = 9 + M * K
    NG = NA + NGY
    g = np.zeros(NG)
    g[3:6] = body.cm_predicted_m
    if init is not None:
        g[0:3], g[3:6], g[6:9] = init.gyro_bias_rad_s, init.cm_zero_spin_m, init.cm_spin_shift_m_per_rad2_s2
        Delta0 = g[9:NA].reshape(M, K)
        for k, name in enumerate(names):
            if name in init.keys:
                Delta0[:, k] = init.coefficients[:, list(init.keys).index(name)]
        kg0 = g[NA:].reshape(-1, 3)
        for c, name in enumerate(extra_gyro or {}):
            if name in init.gyro_keys:
                kg0[c] = init.gyro_coefficients[init.gyro_keys.index(name)]
    pre = [(iv.fit.rates(iv.t_s), iv.fit.rate_dots(iv.t_s), float(np.sum(iv.fit.mean_rate() ** 2))) for iv in db]
    T = np.array([iv.temperature_degC for iv in db])
    Tb = np.array([iv.box_temperature_degC for iv in db])
    hpt = np.array([iv.hpt_bar for iv in db])
    ext = np.stack(list(extra.values()), axis=2) if extra else np.zeros((len(db), M, 0))
    it = 0
    for it in range(1, MAX_ITERATIONS + 1):
        bg, d0, D = g[0:3], g[3:6], g[6:9]
        Delta = g[9:NA].reshape(M, K)
        kg = g[NA:].reshape(-1, 3)
        rows, ys = [], []
        for j in range(len(db)):
            rates, rd, w2 = pre[j]
            d = d0 + D * w2
            corr = -bg - (np.einsum("gk,gk->k", kg, gx[:, j]) if NGY else 0.0)
            q = cm_rate.mean_readings(S, R, d, rates, rd, corr)
            H = cm_rate.jacobian(S, R, d, rates, rd, corr)
            X = np.concatenate([regression.eq20_design(T[j:j + 1], Tb[j:j + 1], hpt[j:j + 1], q[None, :])[0][:, use],
                                ext[j]], axis=1)
            y = db[j].accel_mean_m_s2 - np.einsum("mk,mk->m", X, Delta) - q
            G = np.zeros((M, NG))
            G[:, 0:3] = -H[:, :3]
            G[:, 3:6] = H[:, 3:]
            G[:, 6:9] = w2 * H[:, 3:]
            for c in range(gx.shape[0]):
                G[:, NA + 3 * c:NA + 3 * c + 3] = -H[:, :3] * gx[c, j][None, :]
            if "scale" in keys:  # the scale term D_sigma a_p moves with a_p
                G[:, :9] *= (1.0 + Delta[:, keys.index("scale")])[:, None]
                G[:, NA:] *= (1.0 + Delta[:, keys.index("scale")])[:, None]
            for m in range(M):
                G[m, 9 + m * K:9 + (m + 1) * K] = X[m]
            rows.append(G)
            ys.append(y)
        G = np.vstack(rows)
        y = np.concatenate(ys)
        sc = np.maximum(np.abs(G).max(axis=0), 1e-30)
        U, s, Vt = np.linalg.svd(G / sc, full_matrices=False)
        keep = s > RCOND * s[0]
        step = (Vt[keep].T @ ((U[:, keep].T @ y) / s[keep])) / sc
        g += step
        # Converged when every step is far below its own standard error (noise, not model, then).
        r_now = y - G @ step
        s2_now = float(r_now @ r_now) / max(len(y) - int(keep.sum()), 1)
        se_now = np.sqrt(np.maximum(np.einsum("ij,ij->j", Vt[keep] / s[keep][:, None], Vt[keep] / s[keep][:, None])
                                    * s2_now, 0.0)) / sc
        if np.all(np.abs(step) <= step_tol * np.maximum(se_now, 1e-300)):
            break
    r = y - G @ step
    dof = max(len(y) - int(keep.sum()), 1)
    s2 = float(r @ r) / dof
    cov = (Vt[keep].T / s[keep] ** 2) @ Vt[keep] * s2 / np.outer(sc, sc)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    r_accel = r.reshape(len(db), M)
    return GlobalFit(g[0:3].copy(), se[0:3], g[3:6].copy(), g[6:9].copy(), se[3:6], g[9:NA].reshape(M, K).copy(),
                     se[9:NA].reshape(M, K), names, float(np.sqrt(s2)), np.sqrt((r_accel ** 2).mean(axis=0)), it,
                     int(keep.sum()), NG, s, len(db), cov, r_accel, tuple(extra_gyro or {}),
                     g[NA:].reshape(-1, 3).copy(), se[NA:].reshape(-1, 3),
                     (Vt[keep].T / s[keep]) @ U[:, keep].T / sc[:, None], U[:, keep])
