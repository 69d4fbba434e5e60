"""The RTS smoother: its recursion is filterpy's, segmenting does not change it, it only adds information."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

import streamest
from streamest.ekf import smoother
from streamest.ekf.replay import replay


def test_backward_recursion_equals_filterpy_rts():
    # A linear system whose transition differs from I only in its first three rows, like the EKF's.
    rng = np.random.default_rng(3)
    n, N = 6, 40
    F = np.eye(n)
    F[:3] += 0.05 * rng.normal(size=(3, n))
    Q = np.diag(rng.uniform(1e-4, 1e-3, n))
    H = rng.normal(size=(2, n))
    kf = KalmanFilter(dim_x=n, dim_z=2)
    kf.F, kf.Q, kf.H, kf.R = F, Q, H, np.eye(2) * 0.1
    kf.x, kf.P = np.zeros(n), np.eye(n)
    xp, Pp, xf, Pf = [], [], [], []
    for k in range(N):
        if k:
            kf.predict()
        xp.append(kf.x.copy())
        Pp.append(kf.P.copy())
        kf.update(rng.normal(size=2))
        xf.append(kf.x.copy())
        Pf.append(kf.P.copy())
    xs_ref, Ps_ref, _, _ = kf.rts_smoother(np.array(xf), np.array(Pf), [F] * N, [Q] * N)
    D = np.zeros((N, 3, n))
    D[:] = F[:3] - np.eye(n)[:3]
    out_steps = np.arange(N)
    out_x, out_sig = np.zeros((N, n)), np.zeros((N, n))
    z = np.zeros(n)
    smoother._backward(np.array(xp), np.array(Pp), np.array(xf), np.array(Pf), D, np.zeros((N, n), np.bool_),
                       np.zeros(N, np.bool_), 0,
                       z, np.eye(n), z, np.eye(n), np.zeros((3, n)), np.zeros(n, np.bool_), False,
                       out_steps, out_x, out_sig)
    np.testing.assert_allclose(out_x, xs_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out_sig, np.sqrt(np.einsum("kii->ki", Ps_ref)), rtol=1e-9)


@pytest.fixture(scope="module")
def short_pass(tmp_path_factory):
    """25 min of the pass scenario (seed 2): enough chunks for several smoother segments."""
    path = tmp_path_factory.mktemp("sm") / "pass.mcap"
    streamest.simulate("pass", path, hours=0.42)
    return path


def test_segmenting_does_not_change_the_smoother(short_pass, monkeypatch):
    one = replay(short_pass, smooth=True)  # 600 s segments: three checkpoints
    monkeypatch.setattr(smoother, "SEGMENT_S", 1e9)  # one segment: every step kept
    whole = replay(short_pass, smooth=True)
    assert one.smoothed.x.shape == whole.smoothed.x.shape
    np.testing.assert_allclose(one.smoothed.x, whole.smoothed.x, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(one.smoothed.sigma, whole.smoothed.sigma, rtol=1e-9, atol=1e-18)


def test_smoother_only_adds_information(short_pass):
    run = replay(short_pass, smooth=True)
    sm = run.smoothed
    t, X, S = (np.concatenate(v) for v in (run.trace_t, run.trace_x, run.trace_sig))
    np.testing.assert_array_equal(sm.t, t)  # the smoothed trace is at the filter's output times
    assert np.all(sm.sigma <= S * (1 + 1e-9) + 1e-18)
    # The last output is within a frame block of the end: there the smoother is the filter.
    np.testing.assert_allclose(sm.sigma[-1], S[-1], rtol=0.05)
    # The inertia ratios are constants: from the acquisition on (before it they were a different
    # estimate, reset there) the smoothed value is the final filtered one, and so is its sigma.
    L = run.model.layout
    sl = L.slices["inertia_ratios"]
    after = np.searchsorted(sm.t, run.acquisition.result["t_s"]) + 1
    assert run.acquisition.result["used"] and after < len(sm.t) // 2
    np.testing.assert_allclose(sm.x[after, sl], run.x[sl], atol=1e-9)
    np.testing.assert_allclose(sm.sigma[after, sl], S[-1, sl], rtol=0.02)
    assert np.all(sm.sigma[after, sl] < 0.7 * S[after, sl])  # 25 min of data after it, folded back
    # Through the switch-on the filter's updates were partial (consider): there it is the filter.
    np.testing.assert_allclose(sm.x[0], X[0], rtol=1e-12)


def test_replay_api_smooth_writes_topics(short_pass, tmp_path):
    out = tmp_path / "est.mcap"
    r = streamest.replay(short_pass, out, smooth=True)
    assert r["smoothed"]["samples"] > 1000
    tc = r["smoothed"]["truth_check"]
    # Here the rate error is mostly the gyro bias, not yet resolved after 25 min: the smoother's
    # sigma has to cover it as the filter's does (rms z within 3, both sigmas honest).
    for key in ("filtered", "smoothed"):
        assert np.all(np.array(tc[key]["rate_rms_z"]) < 3.0), (key, tc[key])
    assert "/smoothed/rate_rad_s" in streamest.Recording(out).topics
