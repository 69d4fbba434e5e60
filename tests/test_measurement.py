"""Eq. 16 (accelerometer kinematics), Eq. 1 (factory output model) and Eq. 20 (in-flight errors)."""

from __future__ import annotations

import numpy as np
import pytest

from streamest.model import error_model, kinematics
from streamest.model.sensor_output import (LowPass, counts_to_output, lowpass_group_delay_s,
                                           lowpass_noise_gain, output_to_input)


def test_pure_spin_reading_is_centripetal(body):
    """For uniform spin, the specific force at r from the c.m. is -|W|^2 r_perp (toward the axis)."""
    S, R = body.stack("direction"), body.stack("position_m")
    cm = np.array([0.012, -0.003, -0.13])
    for axis in (np.array([0.0, 1.0, 0.0]), np.array([0.6, 0.0, 0.8])):
        W = 0.3 * axis
        a = kinematics.readings(S, R, cm, W, np.zeros(3))[0]
        r = R - cm
        r_perp = r - np.outer(r @ axis, axis)
        expected = -(0.3 ** 2) * np.einsum("mk,mk->m", S, r_perp)
        np.testing.assert_allclose(a, expected, rtol=0, atol=1e-15)
        # The paper's Eq. 17 writes a_cf = s^T {W}^2 (d_C - R): the same magnitude, opposite sign.
        Wx = np.array([[0, -W[2], W[1]], [W[2], 0, -W[0]], [-W[1], W[0], 0]])
        a_cf_paper = np.einsum("mk,mk->m", S, (Wx @ Wx @ (cm - R).T).T)
        np.testing.assert_allclose(a, -a_cf_paper, atol=1e-15)


def test_angular_acceleration_and_force_terms(body):
    """Euler (W' x r) and the c.m. specific force sigma0 enter Eq. 16 linearly."""
    S, R = body.stack("direction"), body.stack("position_m")
    cm = np.zeros(3)
    wd = np.array([1e-3, -2e-3, 3e-3])
    sigma0 = np.array([1e-5, 2e-5, -3e-5])
    a = kinematics.readings(S, R, cm, np.zeros(3), wd, sigma0)[0]
    expected = np.einsum("mk,mk->m", S, np.cross(wd, R) + sigma0)
    np.testing.assert_allclose(a, expected, atol=1e-16)


def test_specific_force_vector_projects_to_readings(body):
    S, R = body.stack("direction"), body.stack("position_m")
    rng = np.random.default_rng(0)
    rate, wd = rng.normal(0, 0.2, (5, 3)), rng.normal(0, 1e-3, (5, 3))
    cm = np.array([0.01, 0.0, -0.13])
    f = kinematics.specific_force(R, cm, rate, wd)
    np.testing.assert_allclose(np.einsum("nmk,mk->nm", f, S), kinematics.readings(S, R, cm, rate, wd), atol=1e-15)


def test_eq1_round_trip(body):
    """Counts -> a_out (Eq. 1) and back, across the temperature range, to within one count."""
    rng = np.random.default_rng(1)
    n, m = 1000, body.n_accel
    T = rng.uniform(-10, 45, (n, m))
    lsb = body.stack("counts_to_m_s2")
    counts = rng.integers(-32000, 32000, (n, m))
    bias, scale, t_ref = body.stack("bias_poly_m_s2"), body.stack("scale_poly"), body.stack("t_ref_degC")
    a_out = counts_to_output(counts, T, lsb, bias, scale, t_ref)
    a_in = output_to_input(a_out, T, bias, scale, t_ref)
    np.testing.assert_allclose(a_in / lsb, counts, atol=1e-6)
    # At the reference temperature Eq. 1 is bias c0 plus scale c0 times a_in.
    a_ref = counts_to_output(counts[:1], t_ref[None, :], lsb, bias, scale, t_ref)
    np.testing.assert_allclose(a_ref[0], bias[:, 0] + scale[:, 0] * counts[0] * lsb, rtol=1e-12)


def test_lowpass_gain_delay_and_noise():
    """The 3 Hz analog filter: unit DC gain, the stated group delay, the stated noise gain."""
    fs = 30.0
    f = LowPass(3.0, fs, 1, 2)
    y = f(np.ones((300, 1)))
    assert y[-1, 0] == pytest.approx(1.0, abs=1e-9)
    # A slow ramp lags by the group delay at DC.
    t = np.arange(3000) / fs
    f.reset()
    ramp = f(t[:, None] * 1e-3)[:, 0]
    lag_s = np.mean((t[1000:] * 1e-3 - ramp[1000:]) / 1e-3)
    assert lag_s == pytest.approx(lowpass_group_delay_s(3.0, fs, 2), rel=1e-3)
    f.reset()
    z = np.random.default_rng(2).standard_normal((200000, 1))
    assert np.std(f(z)[100:]) == pytest.approx(lowpass_noise_gain(3.0, fs, 2), rel=0.01)
    # Chunked filtering equals filtering at once (the state carries over).
    f.reset()
    whole = f(z[:1000]).copy()
    f.reset()
    parts = np.vstack([f(z[:333]), f(z[333:1000])])
    np.testing.assert_allclose(parts, whole, atol=1e-15)


def test_eq20_error_model():
    """Eq. 20: a_err = D_b + D_alpha T + D_beta T_b + D_pi HPT + D_sigma a_p, linear in each term."""
    coeffs = np.array([[1e-5, 2e-6, -3e-6, 4e-8, 1e-3]])
    T, Tb, hpt, a = np.array([[25.0]]), np.array([[18.0]]), np.array([[80.0]]), np.array([[0.05]])
    X = error_model.regressors(T, Tb, hpt, a)
    got = error_model.error(coeffs, T, Tb, hpt, a)
    np.testing.assert_allclose(got, np.einsum("nmk,mk->nm", X, coeffs))
    # Doubling one coefficient adds its term once more.
    for k in range(5):
        c2 = coeffs.copy()
        c2[0, k] *= 2
        np.testing.assert_allclose(error_model.error(c2, T, Tb, hpt, a) - got, coeffs[0, k] * X[..., k], atol=1e-18)
