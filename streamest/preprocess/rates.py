"""Causal rates of change of housekeeping channels (the EKF's dT/dt regressor)."""

from __future__ import annotations

import numpy as np

RATE_WINDOW_S = 120.0  # trailing least-squares window: long against the readout noise, short against the heating


def causal_slope(t_s: np.ndarray, y: np.ndarray, nuisance: np.ndarray | None = None,
                 history: tuple | None = None, window_s: float = RATE_WINDOW_S) -> tuple[np.ndarray, tuple]:
    """Least-squares slope of y (N, K) over the trailing window_s at each sample, from past samples only.

    nuisance (N,): a regressor fitted alongside (y = a + b t + c u in each window), so that a
    pattern it explains does not leak into the slope: the bus-voltage dips show in the temperature
    readouts, once per revolution. history is the tail the previous call returned; returns the
    slopes (units of y per s; 0 until a window determines them) and the new tail.
    """
    t_s, y = np.asarray(t_s, float), np.asarray(y, float)
    u_s = np.zeros(len(t_s)) if nuisance is None else np.asarray(nuisance, float)
    th, yh, uh = history if history is not None else (np.zeros(0), np.zeros((0, y.shape[1])), np.zeros(0))
    t, v, u = np.concatenate([th, t_s]), np.concatenate([yh, y]), np.concatenate([uh, u_s])
    if len(t) == 0:
        return np.zeros((0, y.shape[1])), (th, yh, uh)
    tr = t - t[-1]  # centred near the windows, for conditioning
    X = np.column_stack([np.ones_like(tr), tr, u])  # (N, 3)

    def window_sums(a: np.ndarray) -> np.ndarray:
        c = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])
        return c[hi] - c[lo]

    hi = np.arange(1, len(t) + 1)
    lo = np.searchsorted(t, t - window_s, side="left")
    XtX = window_sums(X[:, :, None] * X[:, None, :])  # (N, 3, 3)
    Xty = window_sums(X[:, :, None] * v[:, None, :])  # (N, 3, K)
    n = XtX[:, 0, 0]
    # Per window, the nuisance drops out where it does not vary (no dip in the window): decided
    # from the window's own sums, so the slopes do not depend on how the samples came in batches.
    su, suu = XtX[:, 0, 2], XtX[:, 2, 2]
    flat = suu - su * su / np.maximum(n, 1) <= 1e-12 * np.maximum(suu, 1e-300)
    XtX[flat, 2, :] = 0.0
    XtX[flat, :, 2] = 0.0
    XtX[flat, 2, 2] = 1.0
    Xty[flat, 2, :] = 0.0
    p = np.where(flat, 2, 3)
    scale = np.maximum(np.abs(np.einsum("nii->ni", XtX)), 1e-300)  # Jacobi scaling before the solve
    d = 1.0 / np.sqrt(scale)
    A = XtX * d[:, :, None] * d[:, None, :]
    # A slope needs half a window of data: from a few seconds the noise makes it, not the heating.
    ok = (n >= p + 1) & (t - t[lo] >= 0.5 * window_s) & (_condition(A) < 1e8)
    A[~ok] = np.eye(3)
    beta = np.linalg.solve(A, Xty * d[:, :, None]) * d[:, :, None]
    slope = np.where(ok[:, None], beta[:, 1, :], 0.0)
    keep = t > t[-1] - window_s - 1.0
    return slope[len(th):], (t[keep], v[keep], u[keep])


def _condition(A: np.ndarray) -> np.ndarray:
    """The 2-norm condition number of each symmetric (N, 3, 3) matrix: its eigenvalues' largest over
    smallest magnitude, as np.linalg.cond gives (to 1e-13) in half its time (this runs per sample)."""
    e = np.abs(np.linalg.eigvalsh(A))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = e.max(axis=-1) / e.min(axis=-1)
    return np.where(np.isnan(c), np.inf, c)
