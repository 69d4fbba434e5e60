"""Process and measurement models of the EKF, compiled, built on model/ (one source per equation).

Process: Euler's equations (model.rigid_body.euler_rate_dot, Eqs. 2-4) with J = Q0 R(theta) diag(pA C,
pB C, C) R(theta)^T Q0^T, integrated per step by RK4; the other blocks are random walks. Measurements: each accelerometer (1 + scale) * Eq. 16 (model.kinematics.reading) + bias,
with Omega' from the process model; the gyros G Omega + bias.

Jacobians, all analytic: d Omega'/d Omega = -J^-1 ([Omega x] J - [(J Omega) x] + k M),
d Omega'/d tau = J^-1, d Omega'/d k = -J^-1 M Omega, the five inertia parameters through dJ and
dM (rate_dot_jacobian), and the measurements (Eq. 16 is quadratic in Omega, linear in r).
tests/test_ekf_models.py checks all of them against finite differences.

The kernels take three bundles (typed NamedTuples, compiled as such):

    Index     block starts in x (spec/model_file.py), -1 for a block not in the state
    Geometry  the MSS and the prior inertia: what the body fixes
    Terms     the effects the state carries (streamest/effects/): per term its kind (the
              generated effects/compiled.py), where its coefficient is, its direction

The effects' own derivatives come from effects/compiled.py (sympy, from the one term function);
this module chains them with Eq. 16's and Euler's.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from typing import NamedTuple

from ..model.kinematics import reading
from ..model.rigid_body import euler_rate_dot
from ..effects import compiled as gen


class Index(NamedTuple):
    """Block starts in the state vector (spec/model_file.py), -1 for a block not in the state."""

    rate: int
    tau: int
    damp: int
    cm: int
    bias: int
    scale: int
    ratio: int
    axes: int
    gbias: int
    rot: int
    lin: int  # the first linear telemetry term's coefficients (term-major, M each)


class Geometry(NamedTuple):
    """What the body fixes: sensitive axes S (M, 3), positions R (M, 3), gyro axes G (3, 3), the
    predicted c.m., the prior principal axes Q0, the major moment C (kg m^2) and the prior A/C, B/C."""

    S: np.ndarray
    R: np.ndarray
    G: np.ndarray
    cm_prior: np.ndarray
    Q0: np.ndarray
    C: float
    prior_ratios: np.ndarray


class Terms(NamedTuple):
    """The effects the state carries (model file), by target: kind (index into effects/compiled.py
    ACCEL_KINDS, GYRO_KINDS, TORQUE_KINDS; -1 for a torque term whose g comes from telemetry, in
    inputs[11 + 3 t:14 + 3 t]), index (its coefficients' start: M per accelerometer term, 3 per
    gyro term, 1 per torque term), and, for accelerometer terms, the direction per sensor
    (T, M, 3) of force_along_m_s2 with uses_dir 1 where the term takes it."""

    accel_kind: np.ndarray
    accel_index: np.ndarray
    accel_dir: np.ndarray
    accel_uses_dir: np.ndarray
    gyro_kind: np.ndarray
    gyro_index: np.ndarray
    torque_kind: np.ndarray
    torque_index: np.ndarray


def no_terms(n_accel: int) -> Terms:
    """Terms with no effect carried (the bare measurement and process models)."""
    i = np.zeros(0, np.int64)
    return Terms(i, i, np.zeros((0, n_accel, 3)), i, i, i, i, i)


INPUTS = 11  # inputs per frame before the telemetry torque terms: [h (3), h' (3), w, w', known torque drift (3)]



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
def state_inertia(x, ix, geo):
    """J, J^-1 and M of the state x (its inertia parameters, or the prior where not estimated)."""
    ratios = np.empty(2)
    theta = np.zeros(3)
    for k in range(2):
        ratios[k] = x[ix.ratio + k] if ix.ratio >= 0 else geo.prior_ratios[k]
    if ix.axes >= 0:
        theta[:] = x[ix.axes:ix.axes + 3]
    J = np.empty((3, 3))
    Ji = np.empty((3, 3))
    M = np.empty((3, 3))
    inertia(geo.Q0, geo.C, ratios, theta, J, Ji, M)
    return J, Ji, M, ratios, theta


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
def effect_torque(x, w, tm, inputs, dtau_dw):
    """The torque effects' sum p g (3,), N m, and its derivative in Omega (dtau_dw, 3x3, in place)."""
    tau = np.zeros(3)
    for i in range(3):
        for j in range(3):
            dtau_dw[i, j] = 0.0
    g = np.empty(3)
    dg = np.empty((3, 3))
    for t in range(tm.torque_kind.shape[0]):
        p = x[tm.torque_index[t]]
        if tm.torque_kind[t] < 0:
            for i in range(3):
                tau[i] += p * inputs[INPUTS + 3 * t + i]
        else:
            gen.torque_term(tm.torque_kind[t], w, g, dg)
            for i in range(3):
                tau[i] += p * g[i]
                for j in range(3):
                    dtau_dw[i, j] += p * dg[i, j]
    return tau


@njit(cache=True)
def effect_torque_regressor(t, x, w, tm, inputs):
    """g (3,) of torque term t: d tau / d p."""
    g = np.empty(3)
    if tm.torque_kind[t] < 0:
        for i in range(3):
            g[i] = inputs[INPUTS + 3 * t + i]
    else:
        dg = np.empty((3, 3))
        gen.torque_term(tm.torque_kind[t], w, g, dg)
    return g


@njit(cache=True)
def rate_dot(x, ix, geo, tm, inputs, out):
    """Omega' of the state x: Euler's equations with the external torque, the liquid's
    nutation damping -k Q diag(A, B, 0) Q^T Omega (as the simulator models it), the torque
    effects (Terms) and an internal rotor's momentum (rotor_momentum; zeros: none)."""
    J, Ji, M, _r, _t = state_inertia(x, ix, geo)
    w = x[ix.rate:ix.rate + 3]
    dtw = np.empty((3, 3))
    tau = effect_torque(x, w, tm, inputs, dtw)
    if ix.tau >= 0:
        tau += x[ix.tau:ix.tau + 3]
    if ix.damp >= 0:
        tau -= x[ix.damp] * mv3(M, w)
    h, hd = rotor_momentum(x, ix.rot, inputs)
    euler_rate_dot(J, Ji, w, tau, h, hd, out)


@njit(cache=True)
def rate_dot_jacobian(x, ix, geo, tm, inputs, A):
    """A (3, n) = d Omega'/d x, analytic in every parameter (Omega, tau, k, the inertia ratios and
    axes, a rotor's k, the torque effects); a rotor's momentum h enters d Omega'/d Omega through
    Omega x (J Omega + h), and d Omega'/d k_rotor = -J^-1 (w' I + w [Omega x]); a torque effect
    p g(Omega) adds J^-1 p dg/dOmega there and J^-1 g in its own column."""
    n = x.shape[0]
    for i in range(3):
        for j in range(n):
            A[i, j] = 0.0
    J, Ji, M, ratios, theta = state_inertia(x, ix, geo)
    C = geo.C
    w = x[ix.rate:ix.rate + 3]
    L = mv3(J, w)
    h_rot, _hd = rotor_momentum(x, ix.rot, inputs)
    for i in range(3):
        L[i] += h_rot[i]
    Wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    Lx = np.array([[0.0, -L[2], L[1]], [L[2], 0.0, -L[0]], [-L[1], L[0], 0.0]])
    dtw = np.empty((3, 3))
    effect_torque(x, w, tm, inputs, dtw)
    Dw = -mm3(Ji, mm3(Wx, J) - Lx - dtw)
    if ix.damp >= 0:
        Dw -= x[ix.damp] * mm3(Ji, M)
        Dk = -mv3(Ji, mv3(M, w))
        for i in range(3):
            A[i, ix.damp] = Dk[i]
    for i in range(3):
        for j in range(3):
            A[i, ix.rate + j] = Dw[i, j]
            if ix.tau >= 0:
                A[i, ix.tau + j] = Ji[i, j]
    for t in range(tm.torque_kind.shape[0]):
        col = mv3(Ji, effect_torque_regressor(t, x, w, tm, inputs))
        for i in range(3):
            A[i, tm.torque_index[t]] += col[i]
    if ix.rot >= 0:
        Rk = inputs[7] * np.eye(3) + inputs[6] * Wx
        Dk3 = -mm3(Ji, Rk)
        for i in range(3):
            for j in range(3):
                A[i, ix.rot + j] = Dk3[i, j]
    if ix.ratio < 0 and ix.axes < 0:
        return
    # The inertia parameters p enter through J and M only: J Omega' = g(J, M) gives
    #   d Omega'/dp = -J^-1 (dJ Omega' + Omega x (dJ Omega) + k dM Omega),
    # with dJ = dM = C q_a q_a^T for a ratio, and, for an axis angle, dQ = Q [v x] (v the right
    # Jacobian of the rotation times e_k), dJ = Q ([v x] D - D [v x]) Q^T (D_M for dM).
    Rm = np.empty((3, 3))
    rotation(theta, Rm)
    Q = mm3(geo.Q0, Rm)
    wd = np.empty(3)
    rate_dot(x, ix, geo, tm, inputs, wd)
    kd = x[ix.damp] if ix.damp >= 0 else 0.0
    if ix.ratio >= 0:
        for a in range(2):
            q = Q[:, a]
            dJ = np.empty((3, 3))
            for i in range(3):
                for j in range(3):
                    dJ[i, j] = C * q[i] * q[j]
            col = _inertia_column(Ji, dJ, dJ, w, wd, kd)
            for i in range(3):
                A[i, ix.ratio + a] = col[i]
    if ix.axes >= 0:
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
                A[i, ix.axes + kk] = col[i]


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
def propagate(x, dt, ix, geo, tm, inputs, x_out):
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
    r = ix.rate
    rate_dot(x, ix, geo, tm, inputs, k1)
    for i in range(3):
        xs[r + i] = x[r + i] + 0.5 * dt * k1[i]
    rate_dot(xs, ix, geo, tm, inputs, k2)
    for i in range(3):
        xs[r + i] = x[r + i] + 0.5 * dt * k2[i]
    rate_dot(xs, ix, geo, tm, inputs, k3)
    for i in range(3):
        xs[r + i] = x[r + i] + dt * k3[i]
    rate_dot(xs, ix, geo, tm, inputs, k4)
    for i in range(3):
        x_out[r + i] = x[r + i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if ix.tau >= 0:  # a known drift is additive: the Jacobian (rate_dot_jacobian) is unchanged
        for i in range(3):
            x_out[ix.tau + i] += dt * inputs[8 + i]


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
def accel_measurement(x, k, ix, geo, tm, x_lin, wdot, A, h_row):
    """Predicted output of accelerometer k and its Jacobian row h_row (n,), given A = d Omega'/d x:

        z = (1 + scale) a + bias + sum_lin c_l X_l + sum_terms p_t g_t(a, f_t),

    a = Eq. 16 along the sensitive axis, f_t along term t's direction (Terms); x_lin (M, K) the
    linear telemetry terms' regressors at this update. g_t and its partials come from the
    generated terms, so d z / d (Omega, Omega', d) = (1 + scale + sum p dg/da) grad a + sum p dg/df grad f.
    """
    n = x.shape[0]
    w = x[ix.rate:ix.rate + 3]
    d = x[ix.cm:ix.cm + 3] if ix.cm >= 0 else geo.cm_prior
    g_w = np.empty(3)
    g_wd = np.empty(3)
    g_d = np.empty(3)
    a = reading_gradient(geo.S[k], geo.R[k], d, w, wdot, g_w, g_wd, g_d)
    scale = 1.0 + (x[ix.scale + k] if ix.scale >= 0 else 0.0)
    z = scale * a + (x[ix.bias + k] if ix.bias >= 0 else 0.0)
    for j in range(n):
        h_row[j] = 0.0
    gain = scale  # d z / d a
    T = tm.accel_kind.shape[0]
    c_w = np.zeros(3)  # sum over terms of p dg/df grad f
    c_wd = np.zeros(3)
    c_d = np.zeros(3)
    p_w = np.empty(3)
    p_wd = np.empty(3)
    p_d = np.empty(3)
    for t in range(T):
        j = tm.accel_index[t] + k
        p = x[j]
        c = 0.0
        if tm.accel_uses_dir[t]:
            c = reading_gradient(tm.accel_dir[t, k], geo.R[k], d, w, wdot, p_w, p_wd, p_d)
        g, dg_da, dg_dc = gen.accel_term(tm.accel_kind[t], a, c)
        z += p * g
        h_row[j] += g
        gain += p * dg_da
        if tm.accel_uses_dir[t]:
            for i in range(3):
                c_w[i] += p * dg_dc * p_w[i]
                c_wd[i] += p * dg_dc * p_wd[i]
                c_d[i] += p * dg_dc * p_d[i]
    for i in range(3):
        g_w[i] = gain * g_w[i] + c_w[i]
        g_wd[i] = gain * g_wd[i] + c_wd[i]
        g_d[i] = gain * g_d[i] + c_d[i]
    for j in range(n):
        h_row[j] += g_wd[0] * A[0, j] + g_wd[1] * A[1, j] + g_wd[2] * A[2, j]
    for i in range(3):
        h_row[ix.rate + i] += g_w[i]
    if ix.cm >= 0:
        for j in range(3):
            h_row[ix.cm + j] += g_d[j]
    if ix.bias >= 0:
        h_row[ix.bias + k] += 1.0
    if ix.scale >= 0:
        h_row[ix.scale + k] += a
    if ix.lin >= 0:
        M = geo.S.shape[0]
        for term in range(x_lin.shape[1]):
            j = ix.lin + term * M + k
            h_row[j] += x_lin[k, term]
            z += x[j] * x_lin[k, term]
    return z


@njit(cache=True)
def gyro_measurement(x, a, ix, geo, tm, h_row):
    """Predicted output of gyro axis a, G Omega + bias + sum_terms p_t g_t(Omega_a), and its row h_row (n,).

    A gyro term's rate is the tank-axis rate Omega_a (gyro_scale: reading (1 + k_a) along it)."""
    n = x.shape[0]
    for j in range(n):
        h_row[j] = 0.0
    zp = 0.0
    for c in range(3):
        h_row[ix.rate + c] = geo.G[a, c]
        zp += geo.G[a, c] * x[ix.rate + c]
    for t in range(tm.gyro_kind.shape[0]):
        j = tm.gyro_index[t] + a
        g, dg_dw = gen.gyro_term(tm.gyro_kind[t], x[ix.rate + a])
        h_row[ix.rate + a] += x[j] * dg_dw
        h_row[j] += g
        zp += x[j] * g
    if ix.gbias >= 0:
        h_row[ix.gbias + a] = 1.0
        zp += x[ix.gbias + a]
    return zp
