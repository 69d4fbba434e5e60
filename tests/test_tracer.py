"""The residual tracer (issue 20): its dictionary's names, the causal signals it and the EKF share,
the shift-calibrated selection, the signatures of what stays unexplained, traced terms carried by
the model file, and a blind effect found on its channel with its mechanism."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import streamest
from streamest import effects as fx
from streamest.effects import traced
from streamest.preprocess.hk_dynamics import HkDynamics, split, width
from streamest.workflows.diagnosis import tracer
from streamest.workflows.diagnosis.paths import interval_signals

sys.path.insert(0, str(Path(__file__).parent))
import blind_effects  # noqa: E402


def test_every_dictionary_signal_is_an_effect_with_a_name_that_parses_back():
    for target in traced.TARGETS:
        for s in traced.dictionary(target):
            name = traced.name(target, s.name)
            t, sig = traced.parse(name)
            e = fx.get(name)
            assert (t, sig.name, e.target) == (target, s.name, target)
            assert not e.state_dependent  # the EKF computes it from telemetry
    with pytest.raises(ValueError, match="no accel signal 'box_temperature_degC_lag7s'"):
        fx.get("trace_accel_box_temperature_degC_lag7s")
    with pytest.raises(ValueError, match="unknown target 'wheel'"):
        fx.get("trace_wheel_time_h")


def test_housekeeping_dynamics_are_the_same_in_pieces_as_at_once():
    """The EKF computes them span by span, the batch and the tracer over the whole series."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 4000, 1 / 3)
    box = 20 + 2 * np.sin(t / 900) + 0.01 * rng.standard_normal(len(t))
    hpt = np.where(t > 1500, 440 - 0.003 * (t - 1500), 0.0)
    V = 28 - 0.8 * (np.sin(t * 0.4) > 0.95)
    T = 25 + np.outer(np.cos(t / 700), np.ones(6))
    deficit = np.maximum(28 - V, 0)
    ch = {"box_temperature_degC": box, "hpt_bar": hpt, "bus_voltage_V": V, "accel_temperature_degC": T}
    whole = HkDynamics().step(t, ch, deficit)
    d = HkDynamics()
    cuts = np.r_[0, np.sort(rng.choice(np.arange(1, len(t)), 6, replace=False)), len(t)]
    parts = np.vstack([d.step(t[a:b], {k: v[a:b] for k, v in ch.items()}, deficit[a:b]) for a, b in zip(cuts, cuts[1:])])
    assert whole.shape == (len(t), width(6))
    np.testing.assert_allclose(parts, whole, rtol=1e-9, atol=1e-9)
    # A first-order lag of 300 s passes a sine of 1/900 rad/s at 1/sqrt(1 + (1/3)^2) = 0.949 of its amplitude
    lag = split(whole, 6)["box_temperature_degC_lag300s"][:, 0]
    w = t > 2000
    A = np.column_stack([np.sin(t[w] / 900), np.cos(t[w] / 900), np.ones(w.sum())])
    c, *_ = np.linalg.lstsq(A, lag[w], rcond=None)
    assert np.hypot(c[0], c[1]) / 2.0 == pytest.approx(1 / np.sqrt(1 + 1 / 9), rel=0.02)


def test_shift_calibration_tames_slow_noise_and_keeps_white_evidence():
    """A random walk correlates with any slow regressor: plain t says 'significant', z does not;
    a real coefficient on a fast regressor keeps its z."""
    rng = np.random.default_rng(11)
    K = 20000
    walk = np.cumsum(rng.standard_normal(K)) * 0.05 + rng.standard_normal(K)
    slow = np.sin(np.arange(K) / 3000.0)[:, None]
    r = walk - walk.mean()
    d = slow - slow.mean()
    _b, t, z = tracer.zscores(r, d)
    assert abs(t[0]) > 5 and abs(z[0]) < 3.0  # (seeds 12-15 give t of 35-106, z of 0.7-1.6)
    fast = rng.standard_normal((K, 1))
    y = 0.05 * fast[:, 0] + rng.standard_normal(K)
    _b, t, z = tracer.zscores(y - y.mean(), fast - fast.mean())
    assert abs(z[0] - t[0]) < 0.2 * abs(t[0]) and z[0] > 3.0


def test_selection_finds_the_signal_and_nothing_in_noise():
    rng = np.random.default_rng(5)
    K, Q = 6000, 20
    D = rng.standard_normal((K, Q)).cumsum(axis=0) * 0.02 + rng.standard_normal((K, Q))
    N = np.ones((K, 1))
    halves = (np.arange(K // 2), np.arange(K // 2, K))
    y = 0.2 * D[:, 7] + rng.standard_normal(K)
    sel, tried, _r = tracer.select(y, N, D, [f"s{k}" for k in range(Q)], 0.01 / Q, 2, halves)
    assert [s[0] for s in sel] == [7] and abs(sel[0][1] - 0.2) < 0.03
    false = 0
    for seed in range(20):
        y0 = np.random.default_rng(100 + seed).standard_normal(K)
        sel0, _t, _r = tracer.select(y0, N, D, [f"s{k}" for k in range(Q)], 0.01 / Q, 2, halves)
        false += bool(sel0)
    assert false <= 1  # alpha = 0.01 over 20 noise draws: one at most (p = 0.017)


def test_walk_evidence_tells_a_followed_random_walk_from_white_noise_and_a_late_step():
    """A walk the filter follows in part (high-passed at 3000 s, as the EKF's states leave it) wanders on
    each half and gets its density back within the 60 s estimator's scatter (relative 20 % on q at this
    size, and the largest window's pick biases up): 0.6-2 x. White noise and a step in the last fifth
    (a misfit confined to one part of the pass) are not walks; the Allan slope of the followed walk
    is shown too, but it is not the test."""
    rng = np.random.default_rng(8)
    K, q = 21600, 5e-7
    t = np.arange(K, dtype=float)
    white = 4e-5 * rng.standard_normal(K)
    w = np.cumsum(q * rng.standard_normal(K))
    slow = np.zeros(K)
    for i in range(1, K):
        slow[i] = slow[i - 1] + (w[i] - slow[i - 1]) / 3000.0
    followed = w - slow + white
    ew, en = tracer.walk_evidence(followed, 1.0), tracer.walk_evidence(white, 1.0)
    assert ew["replicated"] and 0.6 * q < ew["density_per_sqrt_s"] < 2 * q
    assert not en["replicated"] and min(en["halves_p"]) > tracer.WALK_HALF_P
    late = white + np.where(t > 0.8 * K, 3e-6, 0.0)
    assert tracer.misfit(late, 1.0)["p"] < 0.01 and not tracer.walk_evidence(late, 1.0)["replicated"]
    sw = tracer.signature(followed, t, np.full(K, np.nan), 0.3)
    assert sw["random_walk"]["replicated"] and sw["random_walk_density_per_sqrt_s"] == ew["density_per_sqrt_s"]
    assert "random_walk_density_per_sqrt_s" not in tracer.signature(white, t, np.full(K, np.nan), 0.3)
    assert tracer.misfit(followed, 1.0)["p"] < 1e-6 and tracer.misfit(white, 1.0)["p"] > 1e-3


def test_interval_misfit_is_calibrated_after_the_projection_and_finds_a_wander():
    """Interval residuals after a least-squares fit are anticorrelated by the projection alone; the test
    compares with white data after the same projection. On 56 intervals x 6 sensors with a constant
    and a slow ramp per sensor projected out, white data fail it at about its level (p < 0.01: at most
    4 of 120 sensor draws, binomial 1.2 expected), and a random walk on one sensor fails it."""
    J, M = 56, 6
    tj = np.arange(J, dtype=float)
    cols = []
    for m in range(M):
        for f in (np.ones(J), tj / J, np.sin(tj / 9.0)):
            c = np.zeros((J, M))
            c[:, m] = f
            cols.append(c.ravel())
    B, _ = np.linalg.qr(np.column_stack(cols))
    h = 5
    null = interval_signals.interval_null(B, M, h)
    assert np.all(null[0] < 0)  # the projection's anticorrelation
    rng = np.random.default_rng(12)
    low = 0
    for _draw in range(20):
        r = tracer.project(B, rng.standard_normal(J * M)).reshape(J, M)
        low += sum(interval_signals.interval_misfit(r[:, m], tj, (null[0][m], null[1][m]), h)["p"] < 0.01 for m in range(M))
    assert low <= 4
    y = rng.standard_normal((J, M))
    y[:, 4] += np.cumsum(0.8 * rng.standard_normal(J))
    r = tracer.project(B, y.ravel()).reshape(J, M)
    p = [interval_signals.interval_misfit(r[:, m], tj, (null[0][m], null[1][m]), h)["p"] for m in range(M)]
    assert p[4] < 1e-4 and min(p[:4] + p[5:]) > 1e-3


def test_a_traced_term_is_carried_by_the_model_file_the_ekf_and_the_batch(pass_recording, tmp_path):
    from streamest.ekf.output import summary
    from streamest.ekf.replay import replay
    from streamest.interval_method.run import database
    from streamest.interval_method import effect_regressors as er
    from streamest.interval_method.calibrate import calibrate
    from streamest.spec.model_file import load_model
    from streamest.workflows.diagnosis.model_file import write_model

    term, tq = "trace_accel_box_temperature_degC_lag300s", "trace_torque_hpt_bar_rate"
    m = write_model(None, [term, tq], tmp_path / "m.toml", {term: 1e-5, tq: 1e-3}, None,
                    {"accel_bias_m_s2": [1e-8, 1e-8, 1e-8, 1e-8, 4e-8, 1e-8]})
    _p, db, body = database([pass_recording], None, lambda s: None)
    fm = load_model(body, m)
    assert term in fm.layout.accel_terms and fm.layout.torque_terms == (tq,)
    assert fm.layout.process_noise_density[fm.layout.slices["accel_bias_m_s2"]][4] == pytest.approx(4e-8)
    s = summary(replay(pass_recording, m))
    assert f"accel_term.{term}" in s["final"] and f"torque_term.{tq}" in s["final"]
    assert all(np.isfinite(v["value"]) for v in s["final"][f"accel_term.{term}"].values())
    cal = calibrate(db, body)
    g = er.regressor(term, db, cal.solutions, body, None)
    assert g.shape == (len(db), 6) and np.all(np.isfinite(g))


@pytest.mark.slow
def test_a_blind_lag_and_a_random_walk_are_traced_to_their_sensors_and_mechanisms_and_added(tmp_path):
    """A bias following the box temperature through 400 s on Z4 (the dictionary has 60, 300 and
    1200 s lags) and a bias random walk on X5 (1e-6 per sqrt(s)), on one 3 h pass: the lag traced
    on Z4 to the box temperature's dynamics and added, the walk proposed and accepted as process
    noise on X5's bias with its density within 2x (the window estimator's scatter and bias), no
    term added on X5, and the fit improves."""
    from streamest.workflows.diagnosis import trace_pass

    path = tmp_path / "blind.mcap"
    pl = blind_effects.plugins()
    specs = [fx.parse_spec(s, plugins=pl) for s in ("blind_bias_box_lag400=3.2e-4", "blind_bias_walk=1e-6")]
    streamest.simulate("pass", path, hours=3.0, seed=4, effects=specs)
    r = trace_pass(path)
    exp = blind_effects.EXPECTED["blind_bias_box_lag400"]
    hits = [f for f in r["found"] if f["channel"] == "Z4"]
    assert hits and hits[0]["family"] in exp["family"] and hits[0]["operator"] in exp["operator"]
    assert hits[0]["added"] and r["model_added"]
    assert not [f for f in r["found"] if f.get("added") and f["channel"] != "Z4"]
    walks = [p for p in r["proposals"] if p["accepted"]]
    assert [p["channel"] for p in walks] == ["X5"] and 0.5e-6 < walks[0]["density_per_sqrt_s"] < 2e-6
    assert np.mean(list(r["after"]["nis"].values())) <= np.mean(list(r["before"]["nis"].values())) + 6e-3
    assert r["truth_check_max_abs_z"]["accel_bias_m_s2"]["after"] < r["truth_check_max_abs_z"]["accel_bias_m_s2"]["before"]
