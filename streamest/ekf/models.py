"""Process and measurement models of the EKF, compiled, built on model/ (one source per equation).

Process: Euler's equations (model.rigid_body.euler_rate_dot) with J = Q0 R(theta) diag(pA C,
pB C, C) R(theta)^T Q0^T, integrated per step by RK4; the other blocks are random walks. Measurements: each accelerometer (1 + scale) * Eq. 16 (model.kinematics.reading) + bias,
with Omega' from the process model; the gyros G Omega + bias.

Jacobians, all analytic: d Omega'/d Omega = -J^-1 ([Omega x] J - [(J Omega) x] + k M),
d Omega'/d tau = J^-1, d Omega'/d k = -J^-1 M Omega, the five inertia parameters through dJ and
dM (rate_dot_jacobian), and the measurements (Eq. 16 is quadratic in Omega, linear in r).
tests/test_ekf_models.py checks all of them against finite differences.

Index arguments (i_rate, i_tau, i_damp, ...) are block starts from ekf.layout, -1 for a block not in the state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model.kinematics import reading
from ..model.rigid_body import euler_rate_dot



@njit(cache=True, inline="always")
def mm3(a, b):
    """a b for 3x3 (explicit loops: numba's @ calls BLAS, microseconds for a 3x3)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out


@njit(cache=True, inline="always")
def mv3(a, v):
    """a v for a 3x3 and a 3-vector."""
    out = np.empty(3)
    for i in range(3):
        out[i] = a[i, 0] * v[0] + a[i, 1] * v[1] + a[i, 2] * v[2]
    return out


@njit(cache=True, inline="always")
def congruence3(Q, X):
    """Q X Q^T for 3x3."""
    T = mm3(Q, X)
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = T[i, 0] * Q[j, 0] + T[i, 1] * Q[j, 1] + T[i, 2] * Q[j, 2]
    return out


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
    KK = mm3(K, K)
    for i in range(3):
        for j in range(3):
            out[i, j] += s * K[i, j] + c * KK[i, j]


@njit(cache=True)
def inertia(Q0, C, ratios, theta, J, J_inv, M):
    """J, J^-1 and M = Q diag(A, B, 0) Q^T (tank axes) from A/C, B/C, the axes rotation theta and the prior axes Q0."""
    R = np.empty((3, 3))
    rotation(theta, R)
    Q = mm3(Q0, R)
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


@njit(cache=True, inline="always")
def rotor_momentum(x, i_rot, inputs):
    """An internal rotor's h and h' (tank axes): inputs = [h (3), h' (3), w, w', ...] gives h directly,
    or, with the state's k (kg m^2, J_r times the axis) at i_rot, h = k w and h' = k w'."""
    h = inputs[:3].copy()
    hd = inputs[3:6].copy()
    if i_rot >= 0:
        for i in range(3):
            h[i] += x[i_rot + i] * inputs[6]
            hd[i] += x[i_rot + i] * inputs[7]
    return h, hd


@njit(cache=True)
def rate_dot(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, out):
    """Omega' of the state x: Euler's equations with the external torque, the liquid's
    nutation damping -k Q diag(A, B, 0) Q^T Omega (as the simulator models it) and an internal
    rotor's momentum (rotor_momentum; zeros: none)."""
    J, Ji, M = state_inertia(x, i_ratio, i_axes, Q0, C, prior_ratios)
    tau = np.zeros(3)
    if i_tau >= 0:
        tau[:] = x[i_tau:i_tau + 3]
    w = x[i_rate:i_rate + 3]
    if i_damp >= 0:
        tau -= x[i_damp] * mv3(M, w)
    h, hd = rotor_momentum(x, i_rot, inputs)
    euler_rate_dot(J, Ji, w, tau, h, hd, out)


@njit(cache=True)
def rate_dot_jacobian(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, A):
    """A (3, n) = d Omega'/d x, analytic in every parameter (Omega, tau, k, the inertia ratios and
    axes, a rotor's k); a rotor's momentum h enters d Omega'/d Omega through Omega x (J Omega + h),
    and d Omega'/d k_rotor = -J^-1 (w' I + w [Omega x])."""
    n = x.shape[0]
    for i in range(3):
        for j in range(n):
            A[i, j] = 0.0
    J, Ji, M = state_inertia(x, i_ratio, i_axes, Q0, C, prior_ratios)
    w = x[i_rate:i_rate + 3]
    L = mv3(J, w)
    h_rot, _hd = rotor_momentum(x, i_rot, inputs)
    for i in range(3):
        L[i] += h_rot[i]
    Wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    Lx = np.array([[0.0, -L[2], L[1]], [L[2], 0.0, -L[0]], [-L[1], L[0], 0.0]])
    Dw = -mm3(Ji, mm3(Wx, J) - Lx)
    if i_damp >= 0:
        Dw -= x[i_damp] * mm3(Ji, M)
        Dk = -mv3(Ji, mv3(M, w))
        for i in range(3):
            A[i, i_damp] = Dk[i]
    for i in range(3):
        for j in range(3):
            A[i, i_rate + j] = Dw[i, j]
            if i_tau >= 0:
                A[i, i_tau + j] = Ji[i, j]
    if i_rot >= 0:
        Rk = inputs[7] * np.eye(3) + inputs[6] * Wx
        Dk3 = -mm3(Ji, Rk)
        for i in range(3):
            for j in range(3):
                A[i, i_rot + j] = Dk3[i, j]
    if i_ratio < 0 and i_axes < 0:
        return
    # The inertia parameters p enter through J and M only: J Omega' = g(J, M) gives
    #   d Omega'/dp = -J^-1 (dJ Omega' + Omega x (dJ Omega) + k dM Omega),
    # with dJ = dM = C q_a q_a^T for a ratio, and, for an axis angle, dQ = Q [v x] (v the right
    # Jacobian of the rotation times e_k), dJ = Q ([v x] D - D [v x]) Q^T (D_M for dM).
    ratios = np.empty(2)
    theta = np.empty(3)
    _params(x, i_ratio, i_axes, prior_ratios, ratios, theta)
    Rm = np.empty((3, 3))
    rotation(theta, Rm)
    Q = mm3(Q0, Rm)
    wd = np.empty(3)
    rate_dot(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, wd)
    kd = x[i_damp] if i_damp >= 0 else 0.0
    if i_ratio >= 0:
        for a in range(2):
            q = Q[:, a]
            dJ = np.empty((3, 3))
            for i in range(3):
                for j in range(3):
                    dJ[i, j] = C * q[i] * q[j]
            col = _inertia_column(Ji, dJ, dJ, w, wd, kd)
            for i in range(3):
                A[i, i_ratio + a] = col[i]
    if i_axes >= 0:
        Jr = np.empty((3, 3))
        right_jacobian(theta, Jr)
        d = np.array([ratios[0] * C, ratios[1] * C, C])
        dm = np.array([ratios[0] * C, ratios[1] * C, 0.0])
        X = np.empty((3, 3))
        XM = np.empty((3, 3))
        for kk in range(3):
            v = Jr[:, kk]
            V = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
            for i in range(3):  # [v x] D - D [v x] with D diagonal
                for j in range(3):
                    X[i, j] = V[i, j] * (d[j] - d[i])
                    XM[i, j] = V[i, j] * (dm[j] - dm[i])
            dJ = congruence3(Q, X)
            dM = congruence3(Q, XM)
            col = _inertia_column(Ji, dJ, dM, w, wd, kd)
            for i in range(3):
                A[i, i_axes + kk] = col[i]


@njit(cache=True)
def _inertia_column(Ji, dJ, dM, w, wd, kd):
    """d Omega'/dp for one inertia parameter with derivatives dJ, dM (see rate_dot_jacobian)."""
    dJw = mv3(dJ, w)
    c = np.empty(3)
    c[0] = w[1] * dJw[2] - w[2] * dJw[1]
    c[1] = w[2] * dJw[0] - w[0] * dJw[2]
    c[2] = w[0] * dJw[1] - w[1] * dJw[0]
    return -mv3(Ji, mv3(dJ, wd) + c + kd * mv3(dM, w))


@njit(cache=True)
def right_jacobian(theta, out):
    """The right Jacobian of exp: R(theta + d) = R(theta) exp({J_r d}) to first order (3x3)."""
    a2 = theta[0] ** 2 + theta[1] ** 2 + theta[2] ** 2
    a = np.sqrt(a2)
    T = np.array([[0.0, -theta[2], theta[1]], [theta[2], 0.0, -theta[0]], [-theta[1], theta[0], 0.0]])
    if a < 1e-6:
        c1, c2 = 0.5, 1.0 / 6.0
    else:
        c1, c2 = (1.0 - np.cos(a)) / a2, (a - np.sin(a)) / (a2 * a)
    TT = mm3(T, T)
    for i in range(3):
        for j in range(3):
            out[i, j] = (1.0 if i == j else 0.0) - c1 * T[i, j] + c2 * TT[i, j]


@njit(cache=True)
def propagate(x, dt, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, x_out):
    """One step of the process model: classical Runge-Kutta for Omega, the other blocks (and the
    rotor's h, h' over the step) held, except the torque, which drifts by a known rate
    inputs[8:11] (N m/s, a torque effect the model file declares: ekf/replay.known_torque_rate).

    RK4, not the midpoint rule: the midpoint rule's frequency error (w dt)^2 / 12 is 4.5e-4 of
    the nutation frequency at 0.6 rad/s with 1/3 s steps, and the inertia ratios come from that
    frequency (over the 26 h mission it left A/C and B/C 4 sigma off).
    """
    x_out[:] = x
    k1 = np.empty(3)
    k2 = np.empty(3)
    k3 = np.empty(3)
    k4 = np.empty(3)
    xs = x.copy()
    rate_dot(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, k1)
    for i in range(3):
        xs[i_rate + i] = x[i_rate + i] + 0.5 * dt * k1[i]
    rate_dot(xs, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, k2)
    for i in range(3):
        xs[i_rate + i] = x[i_rate + i] + 0.5 * dt * k2[i]
    rate_dot(xs, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, k3)
    for i in range(3):
        xs[i_rate + i] = x[i_rate + i] + dt * k3[i]
    rate_dot(xs, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, k4)
    for i in range(3):
        x_out[i_rate + i] = x[i_rate + i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if i_tau >= 0:  # a known drift is additive: the Jacobian (rate_dot_jacobian) is unchanged
        for i in range(3):
            x_out[i_tau + i] += dt * inputs[8 + i]


@njit(cache=True)
def reading_gradient(s, R, d, w, wdot, g_w, g_wd, g_d):
    """Eq. 16's reading along s at R (c.m. d) and its gradients in Omega, Omega' and d (in place)."""
    zero = np.zeros(3)
    a = reading(s, R, d, w, wdot, zero, zero, zero)
    r = R - d
    wr = w[0] * r[0] + w[1] * r[1] + w[2] * r[2]
    sw = s[0] * w[0] + s[1] * w[1] + s[2] * w[2]
    sr = s[0] * r[0] + s[1] * r[1] + s[2] * r[2]
    for i in range(3):
        g_w[i] = wr * s[i] + sw * r[i] - 2.0 * sr * w[i]
    g_wd[0] = r[1] * s[2] - r[2] * s[1]  # r x s
    g_wd[1] = r[2] * s[0] - r[0] * s[2]
    g_wd[2] = r[0] * s[1] - r[1] * s[0]
    # a = s^T M r, M = [Omega' x] + Omega Omega^T - |Omega|^2 I, r = R - d: d a / d d = -s^T M
    ww = w[0] ** 2 + w[1] ** 2 + w[2] ** 2
    sxwd0 = s[1] * wdot[2] - s[2] * wdot[1]
    sxwd1 = s[2] * wdot[0] - s[0] * wdot[2]
    sxwd2 = s[0] * wdot[1] - s[1] * wdot[0]
    for j in range(3):
        col = 0.0
        for i in range(3):
            col += s[i] * (w[i] * w[j] - (ww if i == j else 0.0))
        col += sxwd0 if j == 0 else (sxwd1 if j == 1 else sxwd2)
        g_d[j] = -col
    return a


@njit(cache=True)
def accel_measurement(x, k, S, R, cm_prior, i_rate, i_cm, i_bias, i_scale, wdot, A, h_row):
    """Predicted output of accelerometer k, and its Jacobian row h_row (n,) given A = d Omega'/d x."""
    return accel_measurement_terms(x, k, S, R, S, cm_prior, i_rate, i_cm, i_bias, i_scale, -1, -1, wdot, A, h_row)


@njit(cache=True)
def accel_measurement_terms(x, k, S, R, P_tilt, cm_prior, i_rate, i_cm, i_bias, i_scale, i_quad, i_tilt, wdot, A,
                            h_row):
    """accel_measurement with the state-dependent effects of the registry (model/effects.py):

        z = (1 + scale) a + bias + K2 a^2 + theta p^T f,

    a = Eq. 16 along the sensitive axis, f the specific force of Eq. 16 (its component along the
    tilt direction p = P_tilt[k]); K2 (accel_scale_quadratic) at i_quad, theta
    (accel_misalignment) at i_tilt, -1 when not in the state. The linear telemetry terms are
    added by the caller.
    """
    n = x.shape[0]
    w = x[i_rate:i_rate + 3]
    d = x[i_cm:i_cm + 3] if i_cm >= 0 else cm_prior
    g_w = np.empty(3)
    g_wd = np.empty(3)
    g_d = np.empty(3)
    a = reading_gradient(S[k], R[k], d, w, wdot, g_w, g_wd, g_d)
    scale = 1.0 + (x[i_scale + k] if i_scale >= 0 else 0.0)
    gain = scale + (2.0 * x[i_quad + k] * a if i_quad >= 0 else 0.0)  # d z / d a
    for i in range(3):
        g_w[i] *= gain
        g_wd[i] *= gain
        g_d[i] *= gain
    z = scale * a + (x[i_bias + k] if i_bias >= 0 else 0.0)
    if i_quad >= 0:
        z += x[i_quad + k] * a * a
    c = 0.0
    if i_tilt >= 0:
        p_w = np.empty(3)
        p_wd = np.empty(3)
        p_d = np.empty(3)
        c = reading_gradient(P_tilt[k], R[k], d, w, wdot, p_w, p_wd, p_d)
        th = x[i_tilt + k]
        z += th * c
        for i in range(3):
            g_w[i] += th * p_w[i]
            g_wd[i] += th * p_wd[i]
            g_d[i] += th * p_d[i]
    for j in range(n):
        h_row[j] = g_wd[0] * A[0, j] + g_wd[1] * A[1, j] + g_wd[2] * A[2, j]
    for i in range(3):
        h_row[i_rate + i] += g_w[i]
    if i_cm >= 0:
        for j in range(3):
            h_row[i_cm + j] += g_d[j]
    if i_bias >= 0:
        h_row[i_bias + k] += 1.0
    if i_scale >= 0:
        h_row[i_scale + k] += a
    if i_quad >= 0:
        h_row[i_quad + k] += a * a
    if i_tilt >= 0:
        h_row[i_tilt + k] += c
    return z
