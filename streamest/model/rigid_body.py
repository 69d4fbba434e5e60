"""Euler's equations of a rigid body (the paper's Eqs. 2-4), compiled, in any body frame.

In principal axes with Omega = [m1, m2, 1+m3] W0 they read (Eqs. 2-4)
    tau1 = A W0 m1' + (C - B) W0^2 m2 (1 + m3)   etc.;
the general form used here, valid in tank axes with the full tensor J, is
    J Omega' + Omega x (J Omega) = tau        (1)
with an optional internal angular momentum h (a rotor, or the liquid's relative motion):
    J Omega' + Omega x (J Omega + h) = tau - h'.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def cross3(a, b, out):
    """out = a x b for 3-vectors (no allocation)."""
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True, nogil=True)
def euler_rate_dot(J, J_inv, rate, torque, h, h_dot, out):
    """Omega' = J^-1 (tau - h' - Omega x (J Omega + h)), rad/s^2 (Eqs. 2-4 in a general frame)."""
    L0 = J[0, 0] * rate[0] + J[0, 1] * rate[1] + J[0, 2] * rate[2] + h[0]
    L1 = J[1, 0] * rate[0] + J[1, 1] * rate[1] + J[1, 2] * rate[2] + h[1]
    L2 = J[2, 0] * rate[0] + J[2, 1] * rate[1] + J[2, 2] * rate[2] + h[2]
    g0 = torque[0] - h_dot[0] - (rate[1] * L2 - rate[2] * L1)
    g1 = torque[1] - h_dot[1] - (rate[2] * L0 - rate[0] * L2)
    g2 = torque[2] - h_dot[2] - (rate[0] * L1 - rate[1] * L0)
    out[0] = J_inv[0, 0] * g0 + J_inv[0, 1] * g1 + J_inv[0, 2] * g2
    out[1] = J_inv[1, 0] * g0 + J_inv[1, 1] * g1 + J_inv[1, 2] * g2
    out[2] = J_inv[2, 0] * g0 + J_inv[2, 1] * g1 + J_inv[2, 2] * g2


def rate_dot(J_kg_m2: np.ndarray, rate_rad_s: np.ndarray, torque_N_m: np.ndarray) -> np.ndarray:
    """Omega' of a rigid body from Euler's equations, for one state (numpy convenience)."""
    J = np.asarray(J_kg_m2, dtype=float)
    out = np.empty(3)
    z = np.zeros(3)
    euler_rate_dot(J, np.linalg.inv(J), np.asarray(rate_rad_s, float), np.asarray(torque_N_m, float),
                   z, z, out)
    return out


def kinetic_energy(J_kg_m2: np.ndarray, rate_rad_s: np.ndarray) -> np.ndarray:
    """Rotational kinetic energy 0.5 Omega^T J Omega, J, for rates of shape (..., 3)."""
    w = np.asarray(rate_rad_s, float)
    return 0.5 * np.einsum("...i,ij,...j->...", w, J_kg_m2, w)


def angular_momentum(J_kg_m2: np.ndarray, rate_rad_s: np.ndarray) -> np.ndarray:
    """Body-frame angular momentum J Omega, N m s, for rates of shape (..., 3)."""
    return np.asarray(rate_rad_s, float) @ np.asarray(J_kg_m2, float).T


INERTIA_ELEMENTS = ("xx", "yy", "zz", "xy", "xz", "yz")


def inertia_from_elements(p: np.ndarray) -> np.ndarray:
    """The symmetric tensor from its six elements in INERTIA_ELEMENTS order, kg m^2."""
    a, b, c, d, e, f = np.asarray(p, float)
    return np.array([[a, d, e], [d, b, f], [e, f, c]])


def inertia_regressor(rate_rad_s: np.ndarray, rate_dot_rad_s2: np.ndarray) -> np.ndarray:
    """A (N, 3, 6) with J Omega' + Omega x (J Omega) = A p, p = J's six elements (Eqs. 2-4 are
    linear in J: the left side of euler_rate_dot's equation, for least squares over many instants)."""
    w = np.atleast_2d(np.asarray(rate_rad_s, float))
    wd = np.atleast_2d(np.asarray(rate_dot_rad_s2, float))
    out = np.empty((len(w), 3, 6))
    for j in range(6):
        E = inertia_from_elements(np.eye(6)[j])
        out[:, :, j] = wd @ E.T + np.cross(w, w @ E.T)
    return out
