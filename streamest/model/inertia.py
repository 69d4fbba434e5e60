"""Inertia tensor in tank axes and its principal decomposition J = Q diag(A, B, C) Q^T.

Conventions (the paper's): A < B < C (minor, intermediate, major); the columns of Q are the
principal axes e1, e2, e3 expressed in tank axes {XYZ}_S. Each column's sign is chosen so that it
points along the positive tank axis it is closest to, then e3 = e1 x e2 keeps Q right-handed
(for Sloshsat e1 ~ Z_S, e2 ~ X_S, e3 ~ Y_S).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def principal_tensor(Q, d, out):
    """out = Q diag(d) Q^T (3x3, in place; Q, d and out may be sympy objects through .py_func): the
    tensor J from the principal axes Q and moments d = (A, B, C), or the nutation damping's
    M = Q diag(A, B, 0) Q^T with d = (A, B, 0). The one place the product is written."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Q[i, k] * d[k] * Q[j, k]
            out[i, j] = s


@njit(cache=True, nogil=True)
def principal_tensor_inverse(Q, d, out):
    """out = Q diag(d)^-1 Q^T = J^-1 (3x3, in place) from the principal axes Q and moments d."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Q[i, k] / d[k] * Q[j, k]
            out[i, j] = s


def tensor(axes: np.ndarray, moments_kg_m2) -> np.ndarray:
    """J = Q diag(A, B, C) Q^T in tank axes, kg m^2 (principal_tensor)."""
    out = np.empty((3, 3))
    principal_tensor(np.ascontiguousarray(axes, dtype=float), np.asarray(moments_kg_m2, float), out)
    return out


def damping_matrix(J_kg_m2: np.ndarray) -> np.ndarray:
    """M = Q diag(A, B, 0) Q^T of a tensor J: the nutation damping's -k M Omega acts on the transverse rates only."""
    p = principal_axes(J_kg_m2)
    return tensor(p.axes, [p.A, p.B, 0.0])


@dataclass(frozen=True)
class Principal:
    """Principal moments (kg m^2) and axes Q (columns e1, e2, e3 in tank axes)."""

    moments_kg_m2: np.ndarray  # [A, B, C], ascending
    axes: np.ndarray  # Q, 3x3, columns are e1, e2, e3 in tank axes

    @property
    def A(self) -> float:
        """Minor principal moment, kg m^2."""
        return float(self.moments_kg_m2[0])

    @property
    def B(self) -> float:
        """Intermediate principal moment, kg m^2."""
        return float(self.moments_kg_m2[1])

    @property
    def C(self) -> float:
        """Major principal moment, kg m^2."""
        return float(self.moments_kg_m2[2])

    def tensor(self) -> np.ndarray:
        """J = Q diag(A, B, C) Q^T in tank axes, kg m^2."""
        return tensor(self.axes, self.moments_kg_m2)


def principal_axes(J_kg_m2: np.ndarray) -> Principal:
    """Principal moments ascending and right-handed axes aligned with the nearest tank axes."""
    J = np.asarray(J_kg_m2, dtype=float)
    if J.shape != (3, 3) or not np.allclose(J, J.T, atol=1e-12 * max(1.0, np.abs(J).max())):
        raise ValueError("inertia tensor must be a symmetric 3x3 matrix")
    w, V = np.linalg.eigh(0.5 * (J + J.T))
    if w[0] <= 0:
        raise ValueError(f"inertia tensor is not positive definite (moments {w})")
    Q = V.copy()
    for k in range(2):
        i = int(np.argmax(np.abs(Q[:, k])))
        if Q[i, k] < 0:
            Q[:, k] = -Q[:, k]
    Q[:, 2] = np.cross(Q[:, 0], Q[:, 1])
    return Principal(moments_kg_m2=w, axes=Q)


def nutation_ratio(A: float, B: float, C: float) -> float:
    """s = n / W0 = sqrt((C-A)(C-B)/(AB)), the nutation rate over the spin rate (paper, after Eq. 15)."""
    return float(np.sqrt((C - A) * (C - B) / (A * B)))


def nutation_rate(A: float, B: float, C: float, W0: float) -> float:
    """n = W0^2/(E1 E2) = |W0| sqrt((C-A)(C-B)/(AB)), rad/s, the body-frame nutation rate."""
    return abs(W0) * nutation_ratio(A, B, C)


def amplitude_ratio(A: float, B: float, C: float) -> float:
    """r = E1/E2 = sqrt(B(C-B)/(A(C-A))) (paper's nomenclature)."""
    return float(np.sqrt(B * (C - B) / (A * (C - A))))


def ratios_from_r_s(r: float, s: float) -> tuple[float, float]:
    """A/C and B/C from r and s: A/C = (r-s)/(r(1-s^2)), B/C = (1-rs)/(1-s^2) (paper, after Eq. 15)."""
    return (r - s) / (r * (1.0 - s * s)), (1.0 - r * s) / (1.0 - s * s)
