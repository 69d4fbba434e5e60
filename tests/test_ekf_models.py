"""The EKF's Jacobians against central finite differences of its own models, and its effect terms
against the effects' own term functions (one definition each)."""

from __future__ import annotations

import numpy as np
import pytest

from model_text import filter_text

from streamest import effects as fx
from streamest.ekf import kernel_inputs, models
from streamest.spec.model_file import load_layout
from streamest.model import kinematics
from streamest.model.inertia import principal_axes

pytestmark = pytest.mark.boundscheck  # run again with NUMBA_BOUNDSCHECK=1 by .ci/run

ROTOR = np.zeros(models.INPUTS)  # the models' inputs: no internal rotor ([h (3), h' (3), w, w']), no known torque drift


def geometry(body) -> models.Geometry:
    P0 = principal_axes(body.preflight_inertia_kg_m2)
    C = body.preflight_major_moment_kg_m2
    return models.Geometry(body.stack("direction"), body.stack("position_m"), np.ascontiguousarray(body.gyro.axes),
                           body.cm_predicted_m, P0.axes, C, P0.moments_kg_m2[:2] / P0.moments_kg_m2[2])


def setup(body, L=None):
    """A layout, a state away from the prior in every block, and the kernel's bundles."""
    base = load_layout(body)
    L = L or base
    geo = geometry(body)
    rng = np.random.default_rng(3)
    x = np.zeros(L.n)
    x[L.slices["rate_rad_s"]] = [0.004, 0.21, -0.003]
    x[L.slices["torque_N_m"]] = [1e-3, -2e-3, 5e-4]
    x[L.slices["cm_m"]] = body.cm_predicted_m + rng.normal(0, 1e-3, 3)
    x[L.slices["accel_bias_m_s2"]] = rng.normal(0, 1e-4, body.n_accel)
    x[L.slices["accel_scale"]] = rng.normal(0, 1e-3, body.n_accel)
    x[L.slices["inertia_ratios"]] = geo.prior_ratios + [0.01, -0.005]
    x[L.slices["nutation_damping_per_s"]] = 5e-4
    x[L.slices["inertia_axes_rad"]] = [0.01, -0.02, 0.015]
    return L, x, kernel_inputs.index(L), geo, kernel_inputs.terms(L, body)


def _columns(f, x, n_out, step=lambda j, xj: 1e-7 * max(1.0, abs(xj))):
    """Central differences of f (x -> (n_out,)) in every element j of x, with step(j, x_j)."""
    num = np.empty((n_out, len(x)))
    for j in range(len(x)):
        h = step(j, x[j])
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        num[:, j] = (f(xp) - f(xm)) / (2 * h)
    return num


@pytest.mark.parametrize("axes_rad, rotor, k_state", [
    ([0.01, -0.02, 0.015], ROTOR, False), ([0.004, -0.003, -0.25], ROTOR, False),
    ([0.01, -0.02, 0.015], np.r_[0.3, -0.2, 1.5, 0.05, 0.1, -0.2, np.zeros(5)], False),
    ([0.01, -0.02, 0.015], np.r_[np.zeros(6), 900.0, 2.0e4, np.zeros(3)], True)])
def test_rate_dot_jacobian(body, axes_rad, rotor, k_state):
    # The second point is 14 deg about e3, as far as case 1's tensor is from the preflight one:
    # there the rotation's right Jacobian differs from the identity by ~12 %. The third carries an
    # internal rotor (h about half of J Omega), which enters through Omega x (J Omega + h); the
    # fourth a rotor whose k = J_r axis is in the state (h = k w), spinning up at 2e4 rad/s^2.
    L, x, ix, geo, tm = setup(body)
    x[L.slices["inertia_axes_rad"]] = axes_rad
    if k_state:
        ix = ix._replace(rot=L.n)
        x = np.r_[x, 1.0e-3, -5.0e-4, 2.0e-3]
    n = len(x)
    A = np.empty((3, n))
    models.rate_dot_jacobian(x, ix, geo, tm, rotor, A)

    def f(xx):
        out = np.empty(3)
        models.rate_dot(xx, ix, geo, tm, rotor, out)
        return out

    num = _columns(f, x, 3, lambda j, xj: 1e-7 * max(1.0, abs(xj)) if j < L.n else 1e-9)
    np.testing.assert_allclose(A, num, rtol=1e-5, atol=1e-10)
    if k_state:
        assert np.abs(A[:, L.n:]).max() > 1.0  # the rotor's columns are really exercised


def test_rate_dot_is_eulers_equations(body):
    from streamest.model.rigid_body import rate_dot as euler

    L, x, ix, geo, tm = setup(body)
    J, Ji, M, Q = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    models.inertia(geo.Q0, geo.C, x[L.slices["inertia_ratios"]], x[L.slices["inertia_axes_rad"]], J, Ji, M, Q)
    np.testing.assert_allclose(Q @ Q.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(J @ Ji, np.eye(3), atol=1e-12)
    out = np.empty(3)
    models.rate_dot(x, ix, geo, tm, ROTOR, out)
    w = x[L.slices["rate_rad_s"]]
    tau = x[L.slices["torque_N_m"]] - x[L.slices["nutation_damping_per_s"]][0] * (M @ w)
    np.testing.assert_allclose(out, euler(J, w, tau), rtol=1e-12)
    h, h_dot = np.array([0.3, -0.2, 1.5]), np.array([0.05, 0.1, -0.2])
    models.rate_dot(x, ix, geo, tm, np.r_[h, h_dot, np.zeros(5)], out)
    np.testing.assert_allclose(out, Ji @ (tau - h_dot - np.cross(w, J @ w + h)), rtol=1e-12)


def _predict(L, ix, geo, tm, x_lin=None):
    """(z, h) of accelerometer k at a state: the kernel's measurement model."""
    def predict(xx, k):
        wd = np.empty(3)
        models.rate_dot(xx, ix, geo, tm, ROTOR, wd)
        A = np.empty((3, L.n))
        models.rate_dot_jacobian(xx, ix, geo, tm, ROTOR, A)
        h = np.empty(L.n)
        X = x_lin if x_lin is not None else np.zeros((geo.S.shape[0], len(L.accel_terms)))
        return models.accel_measurement(xx, k, ix, geo, tm, X, wd, A, h), h
    return predict


def _check_rows(predict, x, n_accel):
    """Each accelerometer's Jacobian row against central differences of its prediction."""
    for k in range(n_accel):
        _, h = predict(x, k)
        num = _columns(lambda xx: np.array([predict(xx, k)[0]]), x, 1)[0]
        np.testing.assert_allclose(h, num, rtol=1e-5, atol=1e-11)


def test_accel_measurement_jacobian(body):
    L, x, ix, geo, tm = setup(body)
    rng = np.random.default_rng(2)
    x_lin = rng.normal(0, 1.0, (body.n_accel, len(L.accel_terms)))
    x[L.index(f"accel_term.{L.accel_terms[0]}"):] = rng.normal(0, 1e-5, L.n - L.index(f"accel_term.{L.accel_terms[0]}"))
    _check_rows(_predict(L, ix, geo, tm, x_lin), x, body.n_accel)


def _effects_layout(body, tmp_path, accel: list[str], gyro: list[str] = (), torque: list[str] = ()):
    text = filter_text(["temperature", *accel], list(gyro),
                       extra_state="torque_terms = [" + ", ".join(f'"{t}"' for t in torque) + "]")
    p = tmp_path / "effects.toml"
    p.write_text(text)
    return load_layout(body, p)


STATE_ACCEL = [e.name for e in fx.of_target("accel", state_dependent=True)]
STATE_GYRO = [e.name for e in fx.of_target("gyro", state_dependent=True)]


def test_state_dependent_effects_jacobian(body, tmp_path):
    # Every registered state-dependent accelerometer effect changes the reading through the
    # state (a_p, f): their rows, and the rate / c.m. columns they change, against finite
    # differences at non-zero coefficients.
    L = _effects_layout(body, tmp_path, STATE_ACCEL, STATE_GYRO)
    assert L.state_terms == (*STATE_ACCEL, *STATE_GYRO)
    assert L.accel_terms == ("temperature",)
    base, x0, _, geo, _ = setup(body)
    L, x, ix, geo, tm = setup(body, L)
    rng = np.random.default_rng(5)
    for name in STATE_ACCEL:  # large coefficients: a visible 2 K2 a
        x[L.slices[f"accel_term.{name}"]] = rng.normal(0, 0.05, body.n_accel)
    _check_rows(_predict(L, ix, geo, tm), x, body.n_accel)


def test_gyro_terms_jacobian(body, tmp_path):
    L = _effects_layout(body, tmp_path, [], STATE_GYRO)
    L, x, ix, geo, tm = setup(body, L)
    for name in STATE_GYRO:
        x[L.slices[f"gyro_term.{name}"]] = [2e-3, -1e-3, 5e-4]
    for a in range(3):
        h = np.empty(L.n)
        models.gyro_measurement(x, a, ix, geo, tm, h)
        num = _columns(lambda xx: np.array([models.gyro_measurement(xx, a, ix, geo, tm, np.empty(L.n))]), x, 1)[0]
        np.testing.assert_allclose(h, num, rtol=1e-6, atol=1e-12)


def test_torque_terms_jacobian(body, tmp_path):
    # Every torque effect in the state: its coefficient's column J^-1 g and, for a term of the
    # rate, J^-1 p dg/dOmega in the rate columns, against finite differences.
    names = [e.name for e in fx.of_target("torque")]
    L = _effects_layout(body, tmp_path, [], [], names)
    L, x, ix, geo, tm = setup(body, L)
    x[L.slices["torque_N_m"]] = 0.0
    telemetry = [k for k, n in enumerate(names) if not fx.get(n).state_dependent]
    inputs = np.r_[ROTOR, np.random.default_rng(1).normal(0, 1.0, 3 * len(names))]
    for k, n in enumerate(names):
        x[L.index(f"torque_term.{n}")] = 1e-3
    A = np.empty((3, L.n))
    models.rate_dot_jacobian(x, ix, geo, tm, inputs, A)

    def f(xx):
        out = np.empty(3)
        models.rate_dot(xx, ix, geo, tm, inputs, out)
        return out

    np.testing.assert_allclose(A, _columns(f, x, 3), rtol=1e-5, atol=1e-10)
    for k in telemetry:  # a telemetry term's column is J^-1 g with g from the inputs
        assert np.abs(A[:, L.index(f"torque_term.{names[k]}")]).max() > 0


def test_kernel_terms_equal_the_effects_terms(body, tmp_path):
    # One definition per effect: the kernel's value of each state-dependent term (coefficient 1,
    # the others 0) equals the effect's own term on the same state, as the simulator applies it.
    L = _effects_layout(body, tmp_path, STATE_ACCEL, STATE_GYRO)
    L, x, ix, geo, tm = setup(body, L)
    x[L.slices["accel_scale"]] = 0.0
    w, d = x[L.slices["rate_rad_s"]], x[L.slices["cm_m"]]
    wd = np.empty(3)
    models.rate_dot(x, ix, geo, tm, ROTOR, wd)
    S, R = geo.S, geo.R
    zero = np.zeros((1, 3))
    a_n = kinematics.readings(S, R, d[None], w[None], wd[None], zero, zero, zero)
    ctx = fx.EffectContext(reading_m_s2=a_n, rate_rad_s=w[None])
    force = lambda: kinematics.specific_force(R, d[None], w[None], wd[None])  # noqa: E731
    predict = _predict(L, ix, geo, tm)
    base = np.array([predict(x, k)[0] for k in range(body.n_accel)])
    for name in STATE_ACCEL:
        xx = x.copy()
        xx[L.slices[f"accel_term.{name}"]] = 1.0
        got = np.array([predict(xx, k)[0] for k in range(body.n_accel)]) - base
        want = np.broadcast_to(fx.get(name).regressor(ctx, S, force), a_n.shape)[0]
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)
    for name in STATE_GYRO:
        xx = x.copy()
        xx[L.slices[f"gyro_term.{name}"]] = 1.0
        for a in range(3):
            got = (models.gyro_measurement(xx, a, ix, geo, tm, np.empty(L.n))
                   - models.gyro_measurement(x, a, ix, geo, tm, np.empty(L.n)))
            np.testing.assert_allclose(got, fx.get(name).regressor(ctx)[0, a], rtol=1e-12)


def test_generated_jacobians_are_up_to_date():
    # Eq. 16's and Euler's partials are generated from model.kinematics.reading and
    # model.rigid_body.euler_rate_dot (python -m streamest.ekf.codegen); regenerating changes nothing.
    pytest.importorskip("sympy")
    from streamest.ekf import codegen

    assert codegen.TARGET.read_text() == codegen.generate()
