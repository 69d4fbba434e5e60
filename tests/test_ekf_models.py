"""The EKF's Jacobians against central finite differences of its own models."""

from __future__ import annotations

import numpy as np
import pytest

from streamest.ekf import models
from streamest.ekf.layout import load_layout
from streamest.model.inertia import principal_axes


def setup(body):
    L = load_layout(body)
    P0 = principal_axes(body.preflight_inertia_kg_m2)
    C = body.preflight_major_moment_kg_m2
    prior_ratios = P0.moments_kg_m2[:2] / P0.moments_kg_m2[2]
    rng = np.random.default_rng(3)
    x = np.zeros(L.n)
    x[L.slices["rate_rad_s"]] = [0.004, 0.21, -0.003]
    x[L.slices["torque_N_m"]] = [1e-3, -2e-3, 5e-4]
    x[L.slices["cm_m"]] = body.cm_predicted_m + rng.normal(0, 1e-3, 3)
    x[L.slices["accel_bias_m_s2"]] = rng.normal(0, 1e-4, body.n_accel)
    x[L.slices["accel_scale"]] = rng.normal(0, 1e-3, body.n_accel)
    x[L.slices["inertia_ratios"]] = prior_ratios + [0.01, -0.005]
    x[L.slices["nutation_damping_per_s"]] = 5e-4
    x[L.slices["inertia_axes_rad"]] = [0.01, -0.02, 0.015]
    idx = tuple(L.index(b) for b in ("rate_rad_s", "torque_N_m", "nutation_damping_per_s", "inertia_ratios",
                                     "inertia_axes_rad"))
    return L, x, idx, P0.axes, C, prior_ratios


@pytest.mark.parametrize("axes_rad", [[0.01, -0.02, 0.015], [0.004, -0.003, -0.25]])
def test_rate_dot_jacobian(body, axes_rad):
    # The second point is 14 deg about e3, as far as case 1's tensor is from the preflight one:
    # there the rotation's right Jacobian differs from the identity by ~12 %.
    L, x, idx, Q0, C, pr = setup(body)
    x[L.slices["inertia_axes_rad"]] = axes_rad
    A = np.empty((3, L.n))
    models.rate_dot_jacobian(x, *idx, Q0, C, pr, A)
    num = np.empty((3, L.n))
    fp, fm = np.empty(3), np.empty(3)
    for j in range(L.n):
        h = 1e-7 * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        models.rate_dot(xp, *idx, Q0, C, pr, fp)
        models.rate_dot(xm, *idx, Q0, C, pr, fm)
        num[:, j] = (fp - fm) / (2 * h)
    np.testing.assert_allclose(A, num, rtol=1e-5, atol=1e-10)


def test_rate_dot_is_eulers_equations(body):
    from streamest.model.rigid_body import rate_dot as euler

    L, x, idx, Q0, C, pr = setup(body)
    J, Ji, M = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    models.inertia(Q0, C, x[L.slices["inertia_ratios"]], x[L.slices["inertia_axes_rad"]], J, Ji, M)
    np.testing.assert_allclose(J @ Ji, np.eye(3), atol=1e-12)
    out = np.empty(3)
    models.rate_dot(x, *idx, Q0, C, pr, out)
    w = x[L.slices["rate_rad_s"]]
    tau = x[L.slices["torque_N_m"]] - x[L.slices["nutation_damping_per_s"]][0] * (M @ w)
    np.testing.assert_allclose(out, euler(J, w, tau), rtol=1e-12)


def test_accel_measurement_jacobian(body):
    L, x, idx, Q0, C, pr = setup(body)
    S, R = body.stack("direction"), body.stack("position_m")
    i_rate, i_cm, i_b, i_s = (L.index(b) for b in ("rate_rad_s", "cm_m", "accel_bias_m_s2", "accel_scale"))

    def predict(xx, k):
        wd = np.empty(3)
        models.rate_dot(xx, *idx, Q0, C, pr, wd)
        A = np.empty((3, L.n))
        models.rate_dot_jacobian(xx, *idx, Q0, C, pr, A)
        h = np.empty(L.n)
        z = models.accel_measurement(xx, k, S, R, body.cm_predicted_m, i_rate, i_cm, i_b, i_s, wd, A, h)
        return z, h

    for k in range(body.n_accel):
        _, h = predict(x, k)
        num = np.empty(L.n)
        for j in range(L.n):
            step = 1e-7 * max(1.0, abs(x[j]))
            xp, xm = x.copy(), x.copy()
            xp[j] += step
            xm[j] -= step
            num[j] = (predict(xp, k)[0] - predict(xm, k)[0]) / (2 * step)
        np.testing.assert_allclose(h, num, rtol=1e-5, atol=1e-11)
