"""The compiled EKF step against filterpy's ExtendedKalmanFilter, step for step."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

import os

import pytest

from streamest.ekf import filter as kf
from streamest.ekf import models

from test_ekf_models import setup

pytestmark = pytest.mark.boundscheck  # run again with NUMBA_BOUNDSCHECK=1 by .ci/run

ROTOR = np.zeros(models.INPUTS)  # the models' inputs (models.INPUT): no internal rotor, no known torque drift


def test_predict_and_updates_match_filterpy(body):
    L, x0, ix, geo, tm = setup(body)
    n = L.n
    i_rate = ix.rate
    X_lin = np.zeros((body.n_accel, len(L.accel_terms)))
    P0 = np.diag(L.initial_sigma ** 2)
    q_var = np.maximum(L.process_noise_density, 1e-7) ** 2
    dt = 1 / 3
    r_var = (2.16e-4) ** 2 / 10
    rng = np.random.default_rng(5)

    class Ekf(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            out = np.empty(n)
            models.propagate(self.x, dt, ix, geo, tm, ROTOR, out)
            self.x = out

    ref = ExtendedKalmanFilter.__new__(Ekf)
    ExtendedKalmanFilter.__init__(ref, dim_x=n, dim_z=1)
    ref.x = x0.copy()  # 1-D, so that filterpy's x + K y keeps its shape
    ref.P = P0.copy()
    ref.Q = np.diag(q_var * dt)
    x, P = x0.copy(), P0.copy()
    A = np.empty((3, n))
    for step in range(5):
        # filterpy: F from the same Jacobian (to second order in dt, in the rate rows), then its
        # predict (x = f(x), P = F P F^T + Q).
        models.rate_dot_jacobian(ref.x, ix, geo, tm, ROTOR, A)
        Arr = A[:, i_rate:i_rate + 3] * dt
        F = np.eye(n)
        F[i_rate:i_rate + 3] += A * dt + 0.5 * Arr @ (A * dt)
        ref.F = F
        ref.predict()
        kf.predict(x, P, dt, q_var, ix, geo, tm, ROTOR, A)
        np.testing.assert_allclose(x, ref.x, rtol=1e-9, atol=1e-9 * np.abs(ref.x).max())
        np.testing.assert_allclose(P, ref.P, rtol=1e-9, atol=1e-9 * np.abs(ref.P).max())
        for k in range(body.n_accel):
            def hx(xx, k=k):
                wd = np.empty(3)
                AA = np.empty((3, n))
                models.rate_dot(xx, ix, geo, tm, ROTOR, wd)
                models.rate_dot_jacobian(xx, ix, geo, tm, ROTOR, AA)
                h = np.empty(n)
                z = models.accel_measurement(xx, k, ix, geo, tm, X_lin, wd, AA, h)
                return z, h

            z_pred, h = hx(ref.x)
            z = z_pred + rng.normal(0, np.sqrt(r_var))
            ref.update(np.array([z]), lambda xx: hx(xx)[1][None, :], lambda xx: np.array([hx(xx)[0]]), R=r_var)
            ok, _ = kf.update_scalar(x, P, h, z_pred, z, r_var, 1e9)
            assert ok
            # 1e-9 of the largest element: entries that cancel to 1e-9 of it differ at round-off.
            np.testing.assert_allclose(x, ref.x, rtol=1e-9, atol=1e-9 * np.abs(ref.x).max())
            np.testing.assert_allclose(P, ref.P, rtol=1e-9, atol=1e-9 * np.abs(ref.P).max())


def test_gate_rejects_a_spike():
    x = np.zeros(2)
    P = np.eye(2)
    h = np.array([1.0, 0.0])
    ok, nis = kf.update_scalar(x, P, h, 0.0, 10.0, 1.0, 25.0)  # 10 / sqrt(2) sigma: 50 > 25
    assert not ok and nis == 50.0 and np.all(x == 0) and np.all(P == np.eye(2))


@pytest.mark.skipif(os.environ.get("NUMBA_BOUNDSCHECK") != "1", reason="only in the bounds-checked run of .ci/run")
def test_the_bounds_checked_run_checks_bounds():
    """The run that is meant to catch out-of-bounds writes can catch one (NUMBA_BOUNDSCHECK reached numba)."""
    from numba import njit

    @njit
    def poke(a):
        a[3] = 1.0

    with pytest.raises(IndexError):
        poke(np.zeros(3))


def test_every_output_buffer_holds_the_counters_the_kernel_writes():
    """Output.sized is the one allocator of output samples (replay's and the smoother's re-run): its
    counter rows are the kernel's OUT table, whatever that table holds."""
    out = kf.Output.sized(5, 7, 9)
    assert out.stats.shape == (5, kf.OUT.width, 9) and kf.OUT.width == len(kf.OUT_STATS)
    assert [kf.STATS.names[i] for i in kf.OUT_STATS] == list(kf.OUT.names)
