"""The EKF's Jacobians against central finite differences of its own models."""

from __future__ import annotations

import numpy as np
import pytest

from streamest.ekf import models
from streamest.ekf.layout import load_layout
from streamest.model.inertia import principal_axes

ROTOR = np.zeros(11)  # the models' inputs: no internal rotor ([h (3), h' (3), w, w']), no known torque drift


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


@pytest.mark.parametrize("axes_rad, rotor, k_state", [
    ([0.01, -0.02, 0.015], ROTOR, False), ([0.004, -0.003, -0.25], ROTOR, False),
    ([0.01, -0.02, 0.015], np.array([0.3, -0.2, 1.5, 0.05, 0.1, -0.2, 0.0, 0.0]), False),
    ([0.01, -0.02, 0.015], np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 900.0, 2.0e4]), True)])
def test_rate_dot_jacobian(body, axes_rad, rotor, k_state):
    # The second point is 14 deg about e3, as far as case 1's tensor is from the preflight one:
    # there the rotation's right Jacobian differs from the identity by ~12 %. The third carries an
    # internal rotor (h about half of J Omega), which enters through Omega x (J Omega + h); the
    # fourth a rotor whose k = J_r axis is in the state (h = k w), spinning up at 2e4 rad/s^2.
    L, x, idx, Q0, C, pr = setup(body)
    x[L.slices["inertia_axes_rad"]] = axes_rad
    i_rot = -1
    if k_state:
        i_rot = L.n
        x = np.r_[x, 1.0e-3, -5.0e-4, 2.0e-3]
    n = len(x)
    A = np.empty((3, n))
    models.rate_dot_jacobian(x, *idx, Q0, C, pr, i_rot, rotor, A)
    num = np.empty((3, n))
    fp, fm = np.empty(3), np.empty(3)
    for j in range(n):
        h = 1e-7 * max(1.0, abs(x[j])) if j < L.n else 1e-9
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        models.rate_dot(xp, *idx, Q0, C, pr, i_rot, rotor, fp)
        models.rate_dot(xm, *idx, Q0, C, pr, i_rot, rotor, fm)
        num[:, j] = (fp - fm) / (2 * h)
    np.testing.assert_allclose(A, num, rtol=1e-5, atol=1e-10)
    if k_state:
        assert np.abs(A[:, i_rot:]).max() > 1.0  # the rotor's columns are really exercised


def test_rate_dot_is_eulers_equations(body):
    from streamest.model.rigid_body import rate_dot as euler

    L, x, idx, Q0, C, pr = setup(body)
    J, Ji, M = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    models.inertia(Q0, C, x[L.slices["inertia_ratios"]], x[L.slices["inertia_axes_rad"]], J, Ji, M)
    np.testing.assert_allclose(J @ Ji, np.eye(3), atol=1e-12)
    out = np.empty(3)
    models.rate_dot(x, *idx, Q0, C, pr, -1, ROTOR, out)
    w = x[L.slices["rate_rad_s"]]
    tau = x[L.slices["torque_N_m"]] - x[L.slices["nutation_damping_per_s"]][0] * (M @ w)
    np.testing.assert_allclose(out, euler(J, w, tau), rtol=1e-12)
    h, h_dot = np.array([0.3, -0.2, 1.5]), np.array([0.05, 0.1, -0.2])
    models.rate_dot(x, *idx, Q0, C, pr, -1, np.r_[h, h_dot, 0.0, 0.0], out)
    np.testing.assert_allclose(out, Ji @ (tau - h_dot - np.cross(w, J @ w + h)), rtol=1e-12)


def _check_rows(predict, x, n_accel):
    """Each accelerometer's Jacobian row against central differences of its prediction."""
    for k in range(n_accel):
        _, h = predict(x, k)
        num = np.empty(len(x))
        for j in range(len(x)):
            step = 1e-7 * max(1.0, abs(x[j]))
            xp, xm = x.copy(), x.copy()
            xp[j] += step
            xm[j] -= step
            num[j] = (predict(xp, k)[0] - predict(xm, k)[0]) / (2 * step)
        np.testing.assert_allclose(h, num, rtol=1e-5, atol=1e-11)


def test_accel_measurement_jacobian(body):
    L, x, idx, Q0, C, pr = setup(body)
    S, R = body.stack("direction"), body.stack("position_m")
    i_rate, i_cm, i_b, i_s = (L.index(b) for b in ("rate_rad_s", "cm_m", "accel_bias_m_s2", "accel_scale"))

    def predict(xx, k):
        wd = np.empty(3)
        models.rate_dot(xx, *idx, Q0, C, pr, -1, ROTOR, wd)
        A = np.empty((3, L.n))
        models.rate_dot_jacobian(xx, *idx, Q0, C, pr, -1, ROTOR, A)
        h = np.empty(L.n)
        z = models.accel_measurement(xx, k, S, R, body.cm_predicted_m, i_rate, i_cm, i_b, i_s, wd, A, h)
        return z, h

    _check_rows(predict, x, body.n_accel)


def _effects_layout(body, tmp_path):
    from streamest.config.builtin import builtin_path

    text = builtin_path("filter.toml").read_text().replace(
        'accel_terms = ["temperature", "box_temperature", "hpt", "bus_voltage_dip"]',
        'accel_terms = ["temperature", "accel_scale_quadratic", "accel_misalignment"]\ngyro_terms = ["gyro_scale"]')
    p = tmp_path / "effects.toml"
    p.write_text(text)
    return load_layout(body, p)


def test_state_dependent_effects_jacobian(body, tmp_path):
    # K2 and the axis tilt change the reading through the state (a_p, f): their rows, and the
    # rate / c.m. columns they change, against finite differences at non-zero coefficients.
    from streamest.model.effects import tilt_directions

    L = _effects_layout(body, tmp_path)
    assert L.state_terms == ("accel_scale_quadratic", "accel_misalignment", "gyro_scale")
    assert L.accel_terms == ("temperature",)
    _, x0, _, Q0, C, pr = setup(body)
    x = np.zeros(L.n)
    base = load_layout(body)
    for name in ("rate_rad_s", "torque_N_m", "cm_m", "accel_bias_m_s2", "accel_scale", "inertia_ratios",
                 "nutation_damping_per_s", "inertia_axes_rad"):
        x[L.slices[name]] = x0[base.slices[name]]
    rng = np.random.default_rng(5)
    x[L.slices["accel_term.accel_scale_quadratic"]] = rng.normal(0, 0.05, body.n_accel)  # large: a visible 2 K2 a
    x[L.slices["accel_term.accel_misalignment"]] = rng.normal(0, 0.02, body.n_accel)
    idx = tuple(L.index(b) for b in ("rate_rad_s", "torque_N_m", "nutation_damping_per_s", "inertia_ratios",
                                     "inertia_axes_rad"))
    S, R, P = body.stack("direction"), body.stack("position_m"), tilt_directions(body.stack("direction"))
    ii = (L.index("rate_rad_s"), L.index("cm_m"), L.index("accel_bias_m_s2"), L.index("accel_scale"),
          L.term_index("reading_squared"), L.term_index("cross_axis_force"))
    assert min(ii) >= 0

    def predict(xx, k):
        wd = np.empty(3)
        models.rate_dot(xx, *idx, Q0, C, pr, -1, ROTOR, wd)
        A = np.empty((3, L.n))
        models.rate_dot_jacobian(xx, *idx, Q0, C, pr, -1, ROTOR, A)
        h = np.empty(L.n)
        z = models.accel_measurement_terms(xx, k, S, R, P, body.cm_predicted_m, *ii, wd, A, h)
        return z, h

    _check_rows(predict, x, body.n_accel)


def test_state_regressors_equal_the_registry(body):
    # One definition per effect: the EKF's compiled regressors equal the registry's (which the
    # simulator applies) on the same state.
    from streamest.model import effects as fx, kinematics
    from streamest.model.effects import tilt_directions

    S, R = body.stack("direction"), body.stack("position_m")
    w, wd, d = np.array([0.01, 0.3, -0.02]), np.array([1e-4, -2e-5, 3e-4]), body.cm_predicted_m + 1e-3
    zero = np.zeros(3)
    a_n = kinematics.readings(S, R, d[None], w[None], wd[None], zero[None], zero[None], zero[None])
    ctx = fx.EffectContext(accel_nominal_m_s2=a_n, directions=S, rate_rad_s=w[None],
                           specific_force_m_s2=kinematics.specific_force(R, d[None], w[None], wd[None]))
    n = 6 + 2 * body.n_accel
    x = np.zeros(n)
    x[0:3], x[3:6] = w, d
    A = np.zeros((3, n))
    for k in range(body.n_accel):
        h = np.empty(n)
        # K2 = 1 (others absent): z - a = a^2; a tilt of 1 rad: z - a = p^T f
        zq = models.accel_measurement_terms(x, k, S, R, tilt_directions(S), d, 0, 3, -1, -1, 6, -1, wd, A, h)
        x[6 + k] = 1.0
        zq = models.accel_measurement_terms(x, k, S, R, tilt_directions(S), d, 0, 3, -1, -1, 6, -1, wd, A, h) - zq
        x[6 + k] = 0.0
        x[6 + body.n_accel + k] = 1.0
        zt = models.accel_measurement_terms(x, k, S, R, tilt_directions(S), d, 0, 3, -1, -1, -1, 6 + body.n_accel,
                                            wd, A, h)
        x[6 + body.n_accel + k] = 0.0
        np.testing.assert_allclose(zq, fx.get("accel_scale_quadratic").regressor(ctx)[0, k], rtol=1e-12)
        np.testing.assert_allclose(zt - a_n[0, k], fx.get("accel_misalignment").regressor(ctx)[0, k], rtol=1e-9,
                                   atol=1e-15)
