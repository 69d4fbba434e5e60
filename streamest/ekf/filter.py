"""The EKF step, compiled: predict through Euler's equations, then sequential scalar updates of
the gyros and accelerometers with a chi-squared innovation gate, in Joseph form.

One call runs a span of frames (no Python per frame); the state and covariance carry over from
span to span. The equations, as filterpy writes them (tests/test_ekf_filter.py checks the two
agree step for step):

    predict:  x = f(x),  P = F P F^T + Q                  (F = I + dt dOmega'/dx in the rate rows)
    update:   y = z - h(x),  S = H P H^T + R,  K = P H^T / S,  x = x + K y,
              P = (I - K H) P (I - K H)^T + K R K^T      (Joseph form; scalar measurements)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import models

RATIO_MIN = 0.05  # A/C and B/C are held in the physical domain (below, J is near singular)
MAX_REJECTED = 30  # consecutive gated updates of one sensor (10 s of 1/3 s means) before the gate yields


@njit(cache=True)
def transition_rows(A, dt, i_rate):
    """A (3, n) = d Omega'/dx becomes in place E, the rate rows of F - I over dt, to second order."""
    n = A.shape[1]
    Arr = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            Arr[i, k] = A[i, i_rate + k] * dt
    E = A * dt
    for i in range(3):
        for j in range(n):
            A[i, j] = E[i, j] + 0.5 * (Arr[i, 0] * E[0, j] + Arr[i, 1] * E[1, j] + Arr[i, 2] * E[2, j])


@njit(cache=True)
def predict(x, P, dt, q_var, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, A):
    """x <- f(x), P <- F P F^T + Q (in place); A is scratch (3, n), E (the rate rows of F - I) on return.

    inputs = [h, h', w, w'] of an internal rotor over the step (zeros: none; models.rotor_momentum)
    and the torque's known drift, N m/s (models.propagate)."""
    n = x.shape[0]
    models.rate_dot_jacobian(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, A)
    xn = np.empty(n)
    models.propagate(x, dt, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs, xn)
    x[:] = xn
    # F = I + E with E nonzero only in the three rate rows: F P F^T = P + E P + (E P)^T + E P E^T.
    # E to second order, E = A dt + (A_rr dt)(A dt)/2, still in the rate rows only.
    transition_rows(A, dt, i_rate)
    EP = A @ P  # (3, n): the rate rows of E P
    EPE = EP @ A.T  # (3, 3)
    for i in range(3):
        for j in range(n):
            P[i_rate + i, j] += EP[i, j]
    for i in range(3):
        for j in range(n):
            P[j, i_rate + i] += EP[i, j]
    for i in range(3):
        for k in range(3):
            P[i_rate + i, i_rate + k] += EPE[i, k]
    for i in range(n):
        P[i, i] += q_var[i] * dt


@njit(cache=True)
def update_scalar(x, P, h, z_pred, z, r_var, gate, gain_mask=None):
    """One scalar measurement: returns (accepted, normalised innovation squared).

    gain_mask (n,) of 0/1 zeroes the gain of states that this measurement must not move (a
    Schmidt "consider" update); the Joseph form keeps P right for any gain.
    """
    n = x.shape[0]
    u = P @ h
    S = h @ u + r_var
    y = z - z_pred
    nis = y * y / S
    if nis > gate:
        return False, nis
    K = u / S
    if gain_mask is not None:
        K = K * gain_mask
    for i in range(n):
        x[i] += K[i] * y
    # Joseph form, expanded for a scalar: P - K u^T - u K^T + (h P h^T + R) K K^T.
    for i in range(n):
        for j in range(n):
            P[i, j] += -K[i] * u[j] - u[i] * K[j] + S * K[i] * K[j]
    return True, nis


@njit(cache=True)
def _count(stats, k, ok, nis, y2):
    """Book one update of sensor k: accepted (with its NIS and squared innovation) or rejected, and the rejection run."""
    if ok:
        stats[0, k] += 1
        stats[2, k] += nis
        stats[5, k] += y2
        stats[3, k] = 0
    else:
        stats[1, k] += 1
        stats[3, k] += 1


@njit(cache=True)
def hold_physical(x, i_ratio):
    """Hold a = A/C, b = B/C where a rigid body's moments can be: a, b >= RATIO_MIN and the triangle
    inequalities A + B >= C, |A - B| <= C (a + b >= 1, |a - b| <= 1), by the nearest such point."""
    a, b = x[i_ratio], x[i_ratio + 1]
    if a + b < 1.0:  # onto the line a + b = 1
        d = 0.5 * (1.0 - a - b)
        a, b = a + d, b + d
    if a - b > 1.0:
        d = 0.5 * (a - b - 1.0)
        a, b = a - d, b + d
    elif b - a > 1.0:
        d = 0.5 * (b - a - 1.0)
        a, b = a + d, b - d
    x[i_ratio] = max(a, RATIO_MIN)
    x[i_ratio + 1] = max(b, RATIO_MIN)


@njit(cache=True)
def run_span(x, P, t_s, dt_nominal, accel, accel_ok, gyro, gyro_ok, X_lin, i_lin, q_var, q_boost, boost, boost_gain,
             freeze,
             S, R, G, cm_prior, i_rate, i_tau, i_damp, i_cm, i_bias, i_scale, i_ratio, i_axes, i_gbias,
             Q0, C, prior_ratios, r_accel, r_gyro, gate, t_last, emit, out_t, out_x, out_sig, out_stats, stats,
             st_xp, st_Pp, st_xf, st_Pf, st_D, P_tilt, i_quad, i_tilt, i_gscale, inputs, i_rot):
    """Filter the frames of a span; returns (frames done, samples written, t of the last frame).

    For the smoother, when st_xf has rows: per frame the predicted state and covariance (st_xp,
    st_Pp), the filtered ones (st_xf, st_Pf) and the rate rows of Phi - I of the prediction (st_D,
    (N, 3, n); Phi = I + D is the transition, since F differs from I only in the rate rows).
    accel (N, M) in m/s^2 after Eq. 1, gyro (N, 3) rad/s; r_accel (M,), r_gyro (3,) their noise variances; *_ok masks (saturated, missing); X_lin
    (N, M, K) regressors of the K linear error terms whose coefficients start at i_lin (term-major,
    M each); while boost[f] the process noise density q_boost is added (manoeuvres, slosh), and
    while boost[f] or freeze[f] (switch-on) the gyro updates move only the states where
    boost_gain is 1. stats (5, M + 3): accepted, rejected by the gate, the sum of NIS of accepted
    updates, the current run of consecutive rejections (after MAX_REJECTED in a row the gate
    lets the next one through, so that a filter that has lost track re-acquires instead of
    coasting away), withheld (not offered to the filter), and the sum of squared innovations of
    accepted updates. The registry's state-dependent
    effects, where in the state: K2 at i_quad and the tilt toward P_tilt (M, 3) at i_tilt
    (models.accel_measurement_terms), the gyro scale at i_gscale (reading G Omega + k_a Omega_a).
    An output sample (out_t, out_x, out_sig, out_stats) is written after each block where emit is
    true (the caller marks them by absolute block number, so the output does not depend on how
    the stream was cut into spans). inputs (N, 11): an internal rotor over the interval that ends at
    each frame, [h, h', w, w'] (models.rotor_momentum; with its k in the state at i_rot, h = k w),
    then the torque's known drift (3, N m/s; models.propagate),
    zeros without one. Returns frames done = -1 - f when the state stops being
    finite at frame f.
    """
    n = x.shape[0]
    N, M = accel.shape
    K = X_lin.shape[2]
    A = np.empty((3, n))
    h = np.empty(n)
    wd = np.empty(3)
    written = 0
    t_prev = t_last
    store = st_xf.shape[0] > 0
    D = np.zeros((3, n))
    for f in range(N):
        # Predict up to this frame, in steps of at most one nominal frame (gaps are predicted through).
        if store:
            D[:] = 0.0
        if not np.isnan(t_prev):
            gap = t_s[f] - t_prev
            steps = max(1, int(np.ceil(gap / dt_nominal - 1e-6)))
            step = gap / steps
            qs = q_var + q_boost * boost[f]
            for _ in range(steps):
                predict(x, P, step, qs, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs[f], A)
                if store:  # Phi <- (I + E) Phi, E (predict's A on return) in the rate rows only
                    D[:] = D + A + np.ascontiguousarray(A[:, i_rate:i_rate + 3]) @ D
        if store:
            st_xp[f] = x
            st_Pp[f] = P
            st_D[f] = D
        t_prev = t_s[f]
        for a in range(3):
            if not gyro_ok[f, a]:
                continue
            for j in range(n):
                h[j] = 0.0
            zp = 0.0
            for c in range(3):
                h[i_rate + c] = G[a, c]
                zp += G[a, c] * x[i_rate + c]
            if i_gscale >= 0:  # the registry's gyro_scale: delta = k_a Omega_a (tank-axis rate)
                h[i_rate + a] += x[i_gscale + a]
                h[i_gscale + a] = x[i_rate + a]
                zp += x[i_gscale + a] * x[i_rate + a]
            if i_gbias >= 0:
                h[i_gbias + a] = 1.0
                zp += x[i_gbias + a]
            k = M + a
            # Through a manoeuvre the gyros move only the states of boost_gain (rate, torque): the
            # liquid's transient must not teach the filter its inertia or the gyro bias.
            ok, nis = update_scalar(x, P, h, zp, gyro[f, a], r_gyro[a], gate if stats[3, k] < MAX_REJECTED else 1e300,
                                    boost_gain if (boost[f] > 0 or freeze[f] > 0) else None)
            _count(stats, k, ok, nis, (gyro[f, a] - zp) ** 2)
        models.rate_dot(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs[f], wd)
        models.rate_dot_jacobian(x, i_rate, i_tau, i_damp, i_ratio, i_axes, Q0, C, prior_ratios, i_rot, inputs[f], A)
        for k in range(M):
            if not accel_ok[f, k]:
                stats[4, k] += 1  # withheld: saturated, missing, switch-on, manoeuvre
                continue
            zp = models.accel_measurement_terms(x, k, S, R, P_tilt, cm_prior, i_rate, i_cm, i_bias, i_scale, i_quad,
                                                i_tilt, wd, A, h)
            if i_lin >= 0:
                for term in range(K):
                    j = i_lin + term * M + k
                    h[j] += X_lin[f, k, term]
                    zp += x[j] * X_lin[f, k, term]
            ok, nis = update_scalar(x, P, h, zp, accel[f, k], r_accel[k],
                                    gate if stats[3, k] < MAX_REJECTED else 1e300)
            _count(stats, k, ok, nis, (accel[f, k] - zp) ** 2)
        if i_ratio >= 0:  # a model that lacks an effect can push the ratios out of the physical domain
            hold_physical(x, i_ratio)
        finite = True
        for i in range(n):
            if not np.isfinite(x[i]):
                finite = False
        if not finite:
            return -1 - f, written, t_prev
        # Keep P symmetric against round-off over 26 h (the updates mirror; the prediction may not).
        for i in range(n):
            for j in range(i + 1, n):
                v = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = v
                P[j, i] = v
        if store:
            st_xf[f] = x
            st_Pf[f] = P
        if emit[f] and written < out_t.shape[0]:
            out_t[written] = t_s[f]
            out_x[written] = x
            for i in range(n):
                out_sig[written, i] = np.sqrt(max(P[i, i], 0.0))
            for r in range(3):
                for c in range(stats.shape[1]):
                    out_stats[written, r, c] = stats[r, c]
            written += 1
    return N, written, t_prev
