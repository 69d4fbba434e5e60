"""Eq. 20: the residuals of all intervals regressed, per accelerometer, on [1, T, T_b, HPT, a_p].

Ordinary least squares with standard errors from the residual variance; extra candidate
regressors (bus voltage, temperature rate, ...) are tested one at a time for relevance by their
t-statistic, as the paper did when it found the bus voltage irrelevant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.error_model import TERM_KEYS, regressors

RELEVANT_T = 3.0  # |coefficient / stderr| above this: the candidate explains part of the residual


@dataclass
class Regression:
    """Coefficients (M, K) with standard errors, per accelerometer."""

    keys: tuple[str, ...]
    value: np.ndarray
    stderr: np.ndarray
    residual_std: np.ndarray  # (M,) after the fit
    n: int


def eq20_design(T_degC: np.ndarray, Tb_degC: np.ndarray, hpt_bar: np.ndarray, a_p_m_s2: np.ndarray) -> np.ndarray:
    """Eq. 20's regressors per interval and accelerometer, (J, M, 5) (the model's one definition)."""
    return regressors(T_degC, Tb_degC[:, None], hpt_bar[:, None], a_p_m_s2)


def fit(X: np.ndarray, y: np.ndarray, keys: tuple[str, ...] = TERM_KEYS, rcond: float = 1e-10) -> Regression:
    """Per accelerometer m: y[:, m] ~ X[:, m, :] @ coef[m] by least squares, with standard errors."""
    J, M, K = X.shape
    value = np.zeros((M, K))
    stderr = np.full((M, K), np.inf)
    rstd = np.zeros(M)
    for m in range(M):
        A, b = X[:, m, :], y[:, m]
        ok = np.isfinite(b) & np.all(np.isfinite(A), axis=1)
        A, b = A[ok], b[ok]
        # Columns are scaled before the solve (T ~ 20, a_p ~ 0.01): conditioning, not weighting.
        scale = np.maximum(np.abs(A).max(axis=0), 1e-30)
        As = A / scale
        coef, *_ = np.linalg.lstsq(As, b, rcond=rcond)
        r = b - As @ coef
        dof = max(len(b) - K, 1)
        s2 = float(r @ r) / dof
        cov = s2 * np.linalg.pinv(As.T @ As, rcond=rcond)
        value[m] = coef / scale
        stderr[m] = np.sqrt(np.maximum(np.diag(cov), 0.0)) / scale
        rstd[m] = np.sqrt(s2)
    return Regression(keys, value, stderr, rstd, J)


def fit_projected(X: np.ndarray, y: np.ndarray, projectors: list[np.ndarray | None],
                  keys: tuple[str, ...] = TERM_KEYS, rcond: float = 1e-10) -> Regression:
    """Eq. 20 over all intervals with each interval's Eq. 18 unknowns eliminated.

    Interval j's Eq. 18 solution absorbs whatever lies in the span of its Jacobian; only the
    projection P_j (onto the rest) of an error reaches the residual. The coefficients that best
    explain the residuals are then argmin sum_j |P_j (y_j - X_j D)|^2 over all accelerometers at
    once: the fixed point that the paper's repeated per-accelerometer regressions approach, with
    standard errors that show which combinations the data cannot separate. None = no projection
    (an interval where Eq. 18 was not iterated keeps its full residual).
    """
    J, M, K = X.shape
    scale = np.maximum(np.abs(X).reshape(-1, K).max(axis=0), 1e-30)
    Xs = X / scale
    N = np.zeros((M * K, M * K))
    b = np.zeros(M * K)
    rows = 0
    blocks = []
    for j in range(J):
        G = np.zeros((M, M * K))
        for m in range(M):
            G[m, m * K:(m + 1) * K] = Xs[j, m]
        P = np.eye(M) if projectors[j] is None else projectors[j]
        N += G.T @ P @ G
        b += G.T @ P @ y[j]
        rows += int(round(np.trace(P)))
        blocks.append((G, P))
    Ninv = np.linalg.pinv(N, rcond=rcond, hermitian=True)
    coef = Ninv @ b
    rss = sum(float((y[j] - G @ coef) @ P @ (y[j] - G @ coef)) for j, (G, P) in enumerate(blocks))
    s2 = rss / max(rows - M * K, 1)
    se = np.sqrt(np.maximum(np.diag(Ninv) * s2, 0.0))
    value = (coef.reshape(M, K)) / scale
    stderr = se.reshape(M, K) / scale
    return Regression(keys, value, stderr, np.full(M, np.sqrt(s2)), J)


def residual_projector(jacobian: np.ndarray | None) -> np.ndarray | None:
    """I - H H^+ for an interval's resolvable Eq. 18 Jacobian H (M, 5); None when not iterated."""
    if jacobian is None:
        return None
    return np.eye(jacobian.shape[0]) - jacobian @ np.linalg.pinv(jacobian)


def test_candidates(X: np.ndarray, y: np.ndarray, candidates: dict[str, np.ndarray]) -> dict[str, dict]:
    """Each candidate (J, M) added to Eq. 20 alone: its coefficient, stderr, t and relevance per accelerometer."""
    out = {}
    for name, c in candidates.items():
        reg = fit(np.concatenate([X, c[:, :, None]], axis=2), y, TERM_KEYS + (name,))
        t = reg.value[:, -1] / reg.stderr[:, -1]
        out[name] = {"value": reg.value[:, -1].tolist(), "stderr": reg.stderr[:, -1].tolist(),
                     "t": t.tolist(), "relevant": bool(np.any(np.abs(t) > RELEVANT_T))}
    return out
