"""Process and measurement models of the EKF, compiled, built on model/ (one source per equation).

Process: Euler's equations (model.rigid_body.euler_rate_dot) with J = Q0 R(theta) diag(pA C,
pB C, C) R(theta)^T Q0^T, integrated per frame by the midpoint rule; the other blocks are random
walks. Measurements: each accelerometer (1 + scale) * Eq. 16 (model.kinematics.reading) + bias,
with Omega' from the process model; the gyros G Omega + bias.

Jacobians: analytic for Omega, torque and damping (d Omega'/d Omega = -J^-1 ([Omega x] J -
[(J Omega) x] + k M), d Omega'/d tau = J^-1, d Omega'/d k = -J^-1 M Omega) and for the measurements (Eq. 16 is quadratic in Omega, linear in r);
central differences for the five inertia parameters, whose analytic form is long and which
enter only through J. tests/test_ekf_models.py checks all of them against finite differences.

Index arguments (i_rate, i_tau, i_damp, ...) are block starts from ekf.layout, -1 for a block not in the state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model.kinematics import reading
from ..model.rigid_body import euler_rate_dot

H_INERTIA = 1e-6  # central-difference step for the inertia parameters (ratios: 1e-6; angles: 1e-6 rad)


@njit(cache=True)
def rotation(theta, out):
    """exp({theta}) by Rodrigues' formula (3x3)."""
    a = np.sqrt(theta[0] ** 2 + theta[1] ** 2 + theta[2] ** 2)
    for i in range(3):
        for j in range(3):
            out[i, j] = 1.0 if i == j else 0.0
    if a < 1e-15:
        return
    k0, k1, k2 = theta[0] / a, theta[1] / a, theta[2] / a
    s, c = np.sin(a), 1.0 - np.cos(a)
    K = np.array([[0.0, -k2, k1], [k2, 0.0, -k0], [-k1, k0, 0.0]])
    KK = K @ K
    for i in range(3):
        for j in range(3):
            out[i, j] += s * K[i, j] + c * KK[i, j]


@njit(cache=True)
def inertia(Q0, C, ratios, theta, J, J_inv, M):
    """J, J^-1 and M = Q diag(A, B, 0) Q^T (tank axes) from A/C, B/C, the axes rotation theta and the prior axes Q0."""
    R = np.empty((3, 3))
    rotation(theta, R)
    Q = Q0 @ R
    d = np.array([ratios[0] * C, ratios[1] * C, C])
    for i in range(3):
        for j in range(3):
            sj = 0.0
            si = 0.0
            sm = 0.0
            for k in range(3):
                sj += Q[i, k] * d[k] * Q[j, k]
                si += Q[i, k] / d[k] * Q[j, k]
                if k < 2:
                    sm += Q[i, k] * d[k] * Q[j, k]
            J[i, j] = sj
            J_inv[i, j] = si
            M[i, j] = sm


@njit(cache=True)
def _params(x, i_ratio, i_axes, prior_ratios, ratios, theta):
    for k in range(2):
        ratios[k] = x[i_ratio + k] if i_ratio >= 0 else prior_ratios[k]
    for k in range(3):
        theta[k] = x[i_axes + k] if i_axes >= 0 else 0.0


@njit(cache=True)
def state_inertia(x, i_ratio, i_axes, Q0, C, prior_ratios):
    """J, J^-1 and M of the state x (its inertia parameters, or the prior where not estimated)."""
    ratios = np.empty(2)
    theta = np.empty(3)
    _params(x, i_ratio, i_axes, prior_ratios, ratios, theta)
    J = np.empty((3, 3))
    Ji = np.empty((3, 3))
    M = np.empty((3, 3))
    inertia(Q0, C, ratios, theta, J, Ji, M)
    return J, Ji, M


@njit(cache=True)
def rate_dot(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, out):
    """Omega' of the state x: Euler's equations with the external torque and the liquid's
    nutation damping -k Q diag(A, B, 0) Q^T Omega (as the simulator models it)."""
    J, Ji, M = state_inertia(x, i_ratio, i_axes, Q0, C, prior_ratios)
    tau = np.zeros(3)
    if i_tau >= 0:
        tau[:] = x[i_tau:i_tau + 3]
    w = x[i_rate:i_rate + 3]
    if i_damp >= 0:
        tau -= x[i_damp] * (M @ w)
    z = np.zeros(3)
    euler_rate_dot(J, Ji, w, tau, z, z, out)


@njit(cache=True)
def rate_dot_jacobian(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, A):
    """A (3, n) = d Omega'/d x: analytic in Omega, tau and k, central differences in the inertia parameters."""
    n = x.shape[0]
    for i in range(3):
        for j in range(n):
            A[i, j] = 0.0
    J, Ji, M = state_inertia(x, i_ratio, i_axes, Q0, C, prior_ratios)
    w = x[i_rate:i_rate + 3]
    L = J @ w
    Wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    Lx = np.array([[0.0, -L[2], L[1]], [L[2], 0.0, -L[0]], [-L[1], L[0], 0.0]])
    Dw = -Ji @ (Wx @ J - Lx)
    if i_damp >= 0:
        Dw -= x[i_damp] * (Ji @ M)
        Dk = -(Ji @ (M @ w))
        for i in range(3):
            A[i, i_damp] = Dk[i]
    for i in range(3):
        for j in range(3):
            A[i, i_rate + j] = Dw[i, j]
            if i_tau >= 0:
                A[i, i_tau + j] = Ji[i, j]
    xp = x.copy()
    fp = np.empty(3)
    fm = np.empty(3)
    for base, count in ((i_ratio, 2), (i_axes, 3)):
        if base < 0:
            continue
        for k in range(count):
            j = base + k
            xp[j] = x[j] + H_INERTIA
            rate_dot(xp, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, fp)
            xp[j] = x[j] - H_INERTIA
            rate_dot(xp, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, fm)
            xp[j] = x[j]
            for i in range(3):
                A[i, j] = (fp[i] - fm[i]) / (2 * H_INERTIA)


@njit(cache=True)
def propagate(x, dt, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, x_out):
    """One frame of the process model: the midpoint rule for Omega, the other blocks held."""
    k1 = np.empty(3)
    x_out[:] = x
    rate_dot(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, k1)
    xm = x.copy()
    for i in range(3):
        xm[i_rate + i] = x[i_rate + i] + 0.5 * dt * k1[i]
    k2 = np.empty(3)
    rate_dot(xm, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, k2)
    for i in range(3):
        x_out[i_rate + i] = x[i_rate + i] + dt * k2[i]


@njit(cache=True)
def accel_measurement(x, k, S, R, cm_prior, i_rate, i_cm, i_bias, i_scale, wdot, A, h_row):
    """Predicted output of accelerometer k, and its Jacobian row h_row (n,) given A = d Omega'/d x."""
    n = x.shape[0]
    w = x[i_rate:i_rate + 3]
    d = x[i_cm:i_cm + 3] if i_cm >= 0 else cm_prior
    zero = np.zeros(3)
    a = reading(S[k], R[k], d, w, wdot, zero, zero, zero)
    scale = 1.0 + (x[i_scale + k] if i_scale >= 0 else 0.0)
    s = S[k]
    r = R[k] - d
    wr = w[0] * r[0] + w[1] * r[1] + w[2] * r[2]
    sw = s[0] * w[0] + s[1] * w[1] + s[2] * w[2]
    sr = s[0] * r[0] + s[1] * r[1] + s[2] * r[2]
    g_w = np.empty(3)  # d a / d Omega (direct)
    g_wd = np.empty(3)  # d a / d Omega' = r x s
    for i in range(3):
        g_w[i] = wr * s[i] + sw * r[i] - 2.0 * sr * w[i]
    g_wd[0] = r[1] * s[2] - r[2] * s[1]
    g_wd[1] = r[2] * s[0] - r[0] * s[2]
    g_wd[2] = r[0] * s[1] - r[1] * s[0]
    for j in range(n):
        h_row[j] = scale * (g_wd[0] * A[0, j] + g_wd[1] * A[1, j] + g_wd[2] * A[2, j])
    for i in range(3):
        h_row[i_rate + i] += scale * g_w[i]
    if i_cm >= 0:
        # a = s^T M r, M = [Omega' x] + Omega Omega^T - |Omega|^2 I, r = R - d: d a / d d = -s^T M
        ww = w[0] ** 2 + w[1] ** 2 + w[2] ** 2
        for j in range(3):
            col = 0.0
            for i in range(3):
                m = w[i] * w[j] - (ww if i == j else 0.0)
                col += s[i] * m
            # the [Omega' x] part: s^T (Omega' x e_j) = (e_j x s) . Omega' ... = (s x Omega')_j
            sxwd = (s[1] * wdot[2] - s[2] * wdot[1], s[2] * wdot[0] - s[0] * wdot[2], s[0] * wdot[1] - s[1] * wdot[0])
            col += sxwd[j]
            h_row[i_cm + j] += -scale * col
    if i_bias >= 0:
        h_row[i_bias + k] += 1.0
    if i_scale >= 0:
        h_row[i_scale + k] += a
    return scale * a + (x[i_bias + k] if i_bias >= 0 else 0.0)
