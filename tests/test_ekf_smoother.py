"""The RTS smoother: its recursion is filterpy's, segmenting does not change it, it only adds information."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

import streamest
from streamest.ekf import filter as kf
from streamest.ekf import smoother
from streamest.ekf.replay import replay

pytestmark = pytest.mark.boundscheck  # run again with NUMBA_BOUNDSCHECK=1 by .ci/run


R_VAR = 0.1


def _linear_pass(n, N, reset_at, reset_rows, seed=3):
    """A linear system whose transition differs from I only in its first three rows, like the EKF's,
    filtered with two scalar updates a step (filter.update_scalar); at reset_at the states
    reset_rows start afresh (the transition zeroes them, Q gives their fresh variance).
    Returns the transitions, Q, and per step (xp, Pp, xf, Pf, D, [(h, u, y, S) per update])."""
    rng = np.random.default_rng(seed)
    Q = np.diag(rng.uniform(1e-4, 1e-3, n))
    H = rng.normal(size=(2, n))
    Z = np.eye(n)
    Z[list(reset_rows), list(reset_rows)] = 0.0
    x, P = np.zeros(n), np.eye(n)
    u = np.empty(n)
    Fs, Qs, steps = [], [], []
    for k in range(N):
        D = np.zeros((3, n)) if k == 0 else 0.05 * rng.normal(size=(3, n))
        F = np.eye(n)
        F[:3] += D
        Qk = Q.copy()
        if k == reset_at:
            F = F @ Z
            Qk[list(reset_rows), list(reset_rows)] += 2.0
        Fs.append(F)
        Qs.append(Qk)
        if k:
            x, P = F @ x, F @ P @ F.T + Qk
        xp, Pp, rec = x.copy(), P.copy(), []
        for h in H:
            y = rng.normal() - h @ x
            ok, _ = kf.update_scalar(x, P, h, h @ x, h @ x + y, R_VAR, 1e9, None, u)
            assert ok
            rec.append((h, u.copy(), y, h @ u + R_VAR))
        steps.append((xp, Pp, x.copy(), P.copy(), D, rec))
    return Fs, Qs, steps


def _store(n, steps):
    """filter.Store of the given steps, every one kept."""
    st = kf.Store.sized(n, 0, np.ones(len(steps), np.bool_))
    for j, (xp, Pp, xf, Pf, D, rec) in enumerate(steps):
        st.xp[j], st.Pp[j], st.xf[j], st.Pf[j], st.D[j] = xp, Pp, xf, Pf, D
        for i, (h, u, y, S) in enumerate(rec):
            st.h[j, i], st.u[j, i], st.y[j, i], st.S[j, i] = h, u, y, S
    return st


def test_backward_recursion_equals_filterpy_rts():
    """Bryson-Frazier over two pieces (a reset at the second's start, two partial-gain steps in it)
    against filterpy's RTS smoother on the same filtered pass."""
    n, N, reset_at, consider_at = 6, 40, 20, 30
    Fs, Qs, steps = _linear_pass(n, N, reset_at, (0, 1))
    consider = np.zeros(N, np.bool_)
    consider[consider_at:consider_at + 2] = True
    reset = np.zeros(n, np.bool_)
    reset[[0, 1]] = True
    lam, Lam = np.zeros(n), np.zeros((n, n))
    xs, sig = np.zeros((N, n)), np.zeros((N, n))
    x_first, P_first = np.zeros(n), np.zeros((n, n))
    for sl, rs in ((slice(reset_at, N), reset), (slice(0, reset_at), np.zeros(n, np.bool_))):  # last piece first
        m = sl.stop - sl.start
        ox, osg = np.zeros((m, n)), np.zeros((m, n))
        smoother.backward_piece(_store(n, steps[sl]), consider[sl], rs, 0, lam, Lam, np.arange(m), ox, osg,
                                x_first, P_first)
        xs[sl], sig[sl] = ox, osg
    xf, Pf = np.array([s[2] for s in steps]), np.array([s[3] for s in steps])
    # After the partial-gain steps it is RTS from the end; there it is the filter, and up to them
    # RTS ending at the first one's filtered value.
    np.testing.assert_array_equal(xs[consider_at:consider_at + 2], xf[consider_at:consider_at + 2])
    for a, b in ((consider_at + 2, N), (0, consider_at + 1)):
        ref_x, ref_P, _, _ = KalmanFilter(dim_x=n, dim_z=1).rts_smoother(xf[a:b], Pf[a:b], Fs[a:b], Qs[a:b])
        np.testing.assert_allclose(xs[a:b], ref_x, rtol=1e-8, atol=1e-11)
        np.testing.assert_allclose(sig[a:b], np.sqrt(np.einsum("kii->ki", ref_P)), rtol=1e-8)
    np.testing.assert_allclose(x_first, ref_x[0], rtol=1e-8, atol=1e-11)
    np.testing.assert_allclose(P_first, ref_P[0], rtol=1e-8, atol=1e-12)
    assert np.all(sig[:consider_at] < np.sqrt(np.einsum("kii->ki", Pf[:consider_at])))  # information was added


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
