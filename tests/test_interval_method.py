"""The paper's batch calibration (the interval method), stage by stage and end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

import streamest
from streamest.interval_method import cm_rate
from streamest.model import identification
from streamest.model.euler_fit import RateFit, fit_interval
from streamest.model import analytic
from streamest.model.inertia import principal_axes
from streamest.telemetry.mcap_io import Recording, RecordingWriter


def rot(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def test_eq13_factorisation_is_exact():
    for a, b, D in [(0.1, 0.7, [0.9, 1.2]), (-0.3, 2.0, [1.2, 0.9]), (0.6, -1.0, [0.5, 0.52])]:
        M = rot(a) @ np.diag(D) @ rot(b)
        th, d1, d2, ph = identification.factor_2x2(M)
        assert abs(th) <= np.pi / 4 + 1e-12
        np.testing.assert_allclose(rot(th) @ np.diag([d1, d2]) @ rot(ph), M, atol=1e-14)


def synthetic_coefficients(J, rate0_p, tau_p):
    """Tank-axis coefficients [const, u, cos, sin] of Eq. 5 for a body J (exact, no noise)."""
    P = principal_axes(J)
    A, B, C = P.moments_kg_m2
    k = analytic.coefficients(A, B, C, rate0_p, tau_p)
    pc = np.array([[k.E1 * k.c11, k.E1 * k.c21, k.E1 * k.c31, -k.E1 * k.c32],
                   [k.E2 * k.c12, k.E2 * k.c22, k.E2 * k.c32, k.E2 * k.c31],
                   [k.W0, 2 * k.a * k.W0, 0.0, 0.0]])
    return P.axes @ pc, k.n, P


@pytest.mark.parametrize("W0", [-0.16, 0.128])
def test_eqs_9_to_15_recover_an_exact_body(body, world, W0):
    """From exact coefficients and a prior 0.5 kg m^2 off, the iteration finds J and the torque."""
    J = world.inertia_kg_m2
    tau_p = np.array([-1.19e-3, 0.48e-3, -0.007e-3])
    coef, n, P = synthetic_coefficients(J, np.array([2e-3, -1e-3, W0]), tau_p)
    Q0 = principal_axes(body.preflight_inertia_kg_m2).axes
    est = identification.identify(coef, n, Q0, P.C)
    assert est.converged and est.iterations <= 6  # the paper: three cycles
    np.testing.assert_allclose(est.moments_kg_m2, P.moments_kg_m2, rtol=1e-9)
    np.testing.assert_allclose(est.J_kg_m2, J, atol=1e-8)
    np.testing.assert_allclose(est.torque_principal_N_m, tau_p, atol=1e-10)


def test_eq18_recovers_cm_and_rate(body):
    """Exact mean readings from a known c.m. and rate error: Eq. 18 gives them back; the c.m.
    along the rate stays at its prior."""
    S, R = body.stack("direction"), body.stack("position_m")
    coef = np.array([[0.002, 0.0, 0.001, 0.0005], [0.2, 1e-7, 0.0, 0.0], [-0.003, 0.0, -0.0004, 0.001]])
    fit = RateFit(0.0, 300.0, 0.067, 1e-7, coef, np.zeros(3))
    t = np.arange(0.0, 300.0, 1 / 3)
    cm_true = body.cm_predicted_m + np.array([0.0012, 0.0, -0.0021])
    dw_true = np.array([1.5e-4, -2e-4, 3e-4])
    meas = cm_rate.mean_readings(S, R, cm_true, fit.rates(t), fit.rate_dots(t), dw_true)
    sol = cm_rate.solve(meas, fit, t, S, R, body.cm_predicted_m)
    assert sol.iterated
    np.testing.assert_allclose(sol.rate_correction_rad_s, dw_true, atol=1e-8)  # 2e-5 of the gyro noise
    u = fit.mean_rate() / np.linalg.norm(fit.mean_rate())
    e = sol.cm_m - cm_true
    assert np.linalg.norm(e - (e @ u) * u) < 1e-7
    assert abs((sol.cm_m - body.cm_predicted_m) @ u) < 1e-8  # 0.01 um
    assert np.abs(sol.residual_m_s2).max() < 1e-12
    assert sol.singular_values[-1] < 1e-6 * sol.singular_values[0]  # the c.m. along the rate (nutation: not exactly 0)


def test_rate_fit_finds_the_nutation(world):
    """Eq. 5's form fitted to noisy rates: the nutation rate and the coefficients."""
    P = principal_axes(world.inertia_kg_m2)
    k = analytic.coefficients(P.A, P.B, P.C, np.array([2e-3, 1e-3, 0.2]), np.array([1e-3, 0, 1e-4]))
    t = np.arange(0.0, 3 * 2 * np.pi / abs(k.n), 1 / 30)
    w = analytic.rates(t, k) @ P.axes.T + np.random.default_rng(0).normal(0, 5e-4, (len(t), 3))
    f = fit_interval(t, w, P.axes, k.n * 1.1)
    # The Cramer-Rao bound for a frequency from two sinusoids of amplitude A in white noise sigma
    # over T with N samples each: sqrt(12) sigma / (A T sqrt(2 N)); allow 4 of those.
    amp = np.hypot(2e-3, 1e-3)
    crb = np.sqrt(12) * 5e-4 / (amp * t[-1] * np.sqrt(2 * len(t)))
    assert f.nutation_rate_rad_s == pytest.approx(k.n, abs=4 * crb)
    assert np.sqrt(np.mean(f.residual_rms_rad_s ** 2)) == pytest.approx(5e-4, rel=0.05)


def noisy_intervals(body, world, nutation_rad_s, draws, seed):
    """(P, [(identified, formal_sigma)] per draw): one interval of three nutation periods at 0.2 rad/s,
    its transverse rate (nutation_rad_s, 2 values) plus 5e-4 rad/s of white gyro noise, fitted anew per draw."""
    P = principal_axes(world.inertia_kg_m2)
    k = analytic.coefficients(P.A, P.B, P.C, np.array([*nutation_rad_s, 0.2]), np.zeros(3))
    t = np.arange(0.0, 3 * 2 * np.pi / abs(k.n), 1 / 30)
    w0 = analytic.rates(t, k) @ P.axes.T
    Q0 = principal_axes(body.preflight_inertia_kg_m2).axes
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(draws):
        f = fit_interval(t, w0 + rng.normal(0, 5e-4, w0.shape), P.axes, k.n)
        out.append((identification.identify(f.coefficients, f.nutation_rate_rad_s, Q0, P.C),
                    identification.formal_sigma(f.coefficients, f.coefficient_covariance(), f.nutation_rate_rad_s, Q0, P.C)))
    return P, out


def test_formal_sigma_of_the_moments_is_the_scatter_over_noise_draws(body, world):
    """Issue 21: an interval's formal 1-sigma of A and B (its rate fit's noise through Eqs. 9-15)
    against the scatter of 120 independent noise draws of the same interval. A nutation
    (1.2e-3 rad/s against 5e-4 rad/s of gyro noise per sample: r = 0.94 stays below 1 in every draw)."""
    P, draws = noisy_intervals(body, world, (1.0e-3, 0.7e-3), 120, 21)
    assert all(est.converged and sig is not None for est, sig in draws)
    moments = np.array([est.moments_kg_m2[:2] for est, _ in draws])
    formal = np.array([sig[0][:2] for _, sig in draws])
    scatter, typical = np.std(moments, axis=0, ddof=1), np.median(formal, axis=0)
    # 120 draws give the scatter to 6.5 % (1 sigma); the formal sigma is a linearisation: 25 %.
    np.testing.assert_allclose(typical, scatter, rtol=0.25)
    assert np.all(typical > 1e-4 * P.C)  # not negligible: what the group sigmas are built from


def test_the_noise_bias_of_a_weak_nutation_is_taken_off(body, world):
    """Issue 21: near A ~ B the noise pushes the two moments apart (r from a 2x2 SVD). At 4.9e-4
    rad/s of nutation against 5e-4 rad/s of gyro noise the raw estimates are 0.3 sigma apart from
    the truth on average over 150 draws; formal_sigma's second-order bias leaves a third of that."""
    P, draws = noisy_intervals(body, world, (4e-4, 2.8e-4), 150, 5)
    # A few draws give A > B (refused), or a sigma point beyond it (no bias estimate): left out.
    kept = [(est.moments_kg_m2[:2], sig[2][:2]) for est, sig in draws if est.converged and sig is not None and sig[2] is not None]
    assert len(kept) > 130
    raw = np.array([m for m, _ in kept])
    corrected = np.array([m - b for m, b in kept])
    sd, true = raw.std(0), np.array([P.A, P.B])
    b_raw, b_cor = (raw.mean(0) - true) / sd, (corrected.mean(0) - true) / sd
    assert b_raw[0] < -0.2 and b_raw[1] > 0.2, b_raw  # apart: A low, B high
    assert np.all(np.abs(b_cor) < 0.5 * np.abs(b_raw)), (b_raw, b_cor)


def test_a_tilt_the_fit_does_not_carry_lands_in_the_scale_sigma(body):
    """Issue 21: GlobalFit.considered adds what an effect of its prior size would move the estimates
    by, through the fit's own gain; the estimates are unchanged."""
    from streamest.interval_method import global_fit

    rng = np.random.default_rng(3)
    J, M, K = 8, body.n_accel, 5
    NG = 9 + M * K
    gain = rng.normal(0, 1e-3, (NG, J * M))
    cov = np.diag(rng.uniform(1, 2, NG)) * 1e-12
    f = global_fit.GlobalFit(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.ones((M, K)),
                             np.zeros((M, K)), ("bias",) * K, 1e-6, np.zeros(M), 1, NG, NG, np.ones(NG), J, cov,
                             np.zeros((J, M)), gain=gain)
    X = rng.normal(0, 0.1, (J, M))
    g = f.considered({"tilt": (X, 2e-3)})
    cols = np.zeros((J * M, M))
    for m in range(M):
        cols[m::M, m] = X[:, m] * 2e-3  # rows j-major: interval j's M sensors together
    expected = cov + gain @ cols @ cols.T @ gain.T
    np.testing.assert_allclose(g.covariance, expected, rtol=1e-12)
    np.testing.assert_allclose(g.stderr, np.sqrt(np.diag(expected))[9:].reshape(M, K), rtol=1e-12)
    assert np.array_equal(g.coefficients, f.coefficients)
    assert f.considered({}) is f


@pytest.fixture(scope="module")
def case_results(tmp_path_factory):
    out = {}
    for name in ("case1", "case2"):
        path = tmp_path_factory.mktemp(name) / f"{name}.mcap"
        streamest.simulate(name, path)
        rec = Recording(path)
        out[name] = (streamest.batch(path), rec.metadata("streamest.simulation"), path)
    return out


@pytest.mark.parametrize("name, intervals", [("case1", 11), ("case2", 7)])
def test_inertia_of_the_paper_cases(case_results, name, intervals):
    r, md, _ = case_results[name]
    J = np.array(md["inertia_kg_m2"])
    P = principal_axes(J)
    g = max(r["inertia"]["groups"], key=lambda g: g["intervals"])
    assert g["intervals"] == intervals  # three nutation cycles each, as in Tables 4 and 5
    m = np.array(g["principal_moments_kg_m2"])
    se = np.array(g["principal_moments_stderr_kg_m2"])
    # The paper's claim is 1 %; each estimate is also within 3 standard errors of the truth.
    assert np.all(np.abs(m[:2] / P.moments_kg_m2[:2] - 1) < 0.01)
    assert np.all(np.abs(m[:2] - P.moments_kg_m2[:2]) < 3 * se[:2])
    off = np.abs(np.array(g["J_kg_m2"]) - J)[~np.eye(3, dtype=bool)]
    assert off.max() < 0.05
    # The torque (principal axes): truth is the scenario's total, within the reported scatter.
    from streamest.sim.scenario import load_scenario

    tau_true = load_scenario(name).torque_principal_N_m
    assert np.all(np.abs(np.array(g["torque_N_m"])[:2] - tau_true[:2]) < np.array(g["torque_std_N_m"])[:2])
    # Figs. 9-10: integrating Euler's equations from the identified values follows the fit.
    assert g["integration_rms_rad_s"] < 5e-5


def test_case_results_are_complete_json(case_results, tmp_path):
    r, _, path = case_results["case1"]
    assert {"intervals", "accelerometers", "inertia", "leak", "gyro_check"} <= set(r)
    a = r["accelerometers"]["X3"]
    assert set(a["std_before_m_s2"]) == {"iterated", "all"} and set(a["std_after_m_s2"]) == {"iterated", "all"}
    assert set(a["coefficients"]) == {"bias", "temperature", "box_temperature", "hpt", "scale"}
    # One spin rate: Eq. 20 cannot be separated, and the result says so rather than guessing.
    assert r["notes"] and not a["coefficients"]["bias"]["determined"]
    json.dumps(r, allow_nan=False)
    g = r["gyro_check"][0]["gyro"]
    assert g["revolutions"] >= 90  # ~100 revolutions at 0.16 rad/s over the steady part
    # The raw gyro is off by its bias along the spin axis, 1.4e-4 rad/s: the dips show it.
    assert abs(g["rate_from_dips_rad_s"] - g["gyro_rate_rad_s"]) == pytest.approx(1.4e-4, abs=4e-5)


@pytest.fixture(scope="module")
def pass_result(tmp_path_factory):
    path = tmp_path_factory.mktemp("pass") / "pass.mcap"
    streamest.simulate("pass", path)
    return streamest.batch(path, tmp_path_factory.mktemp("out")), Recording(path).metadata("streamest.simulation"), path


@pytest.mark.slow
def test_pass_calibration_recovers_eq20(pass_result):
    """A 6 h pass with plateaus from 0.05 to 0.6 rad/s: Eq. 20 determined, residuals reduced."""
    r, md, _ = pass_result
    assert r["counts"]["corrections"] >= 1 and not r["notes"]
    pre = r["preprocessing"][0]
    assert sum(pre["saturated"].values()) > 0 and sum(pre["spikes"].values()) > 0 and pre["dips"] > 100
    for name, a in r["accelerometers"].items():
        assert a["std_after_m_s2"]["iterated"] < 0.8 * a["std_before_m_s2"]["iterated"]
        assert a["std_after_m_s2"]["iterated"] < 2e-6  # the paper's Table 2: 1.7-4.9e-6
        assert a["std_after_m_s2"]["iterated"] < 1.5 * a["std_noise_floor_m_s2"]
        for term, c in a["coefficients"].items():
            truth = md["apparent_hpt_coefficient_m_s2_per_bar"][name] if term == "hpt" else md["accel_errors"][name][term]
            assert c["determined"]
            assert abs(c["value"] - truth) < 3 * c["stderr"], (name, term, c, truth)
    assert not r["candidates"]["bus_voltage_V"]["relevant"]  # as the paper found
    f = r["eq20_fit"]
    np.testing.assert_allclose(f["gyro_bias_rad_s"], md["gyro_bias_rad_s"], atol=5 * max(f["gyro_bias_stderr_rad_s"]))


@pytest.mark.slow
def test_pass_leak_and_gyro_check(pass_result):
    r, md, _ = pass_result
    (opening,) = r["leak"]["tank_openings"]
    w = md["world"]
    tq_true = np.array(w["leak_torque_N_m_per_bar"]) * 440.0
    tq = np.array(opening["torque"]["torque_N_m"])
    assert np.linalg.norm(tq - tq_true) < 0.2 * np.linalg.norm(tq_true)
    f_true = np.array(w["leak_force_N_per_bar"]) * opening["jump"]["hpt_after_bar"]
    f = np.array(opening["jump"]["force_N"])
    assert abs(np.linalg.norm(f) / np.linalg.norm(f_true) - 1) < 0.2
    for g in r["gyro_check"]:
        assert abs(g["iterated_rate"]["time_deficit_s"]) < abs(g["gyro"]["time_deficit_s"]) + 1.0
    assert set(r["outputs"]) == {"json", "report", "figures"} and len(r["outputs"]["figures"]) == 4


def test_no_usable_interval_is_a_clear_error(tmp_path):
    path = tmp_path / "short.mcap"
    streamest.simulate("steady", path, hours=0.1)  # 360 s: all inside the 500 s switch-on transient
    with pytest.raises(ValueError, match="no usable near-steady interval"):
        streamest.batch(path)


def test_missing_housekeeping_still_calibrates(case_results, tmp_path):
    """A recording whose housekeeping stream is missing: processed, and the gaps in it reported."""
    _, _, path = case_results["case1"]
    rec = Recording(path)
    tel = rec.read()
    bare = tmp_path / "nohk.mcap"
    with RecordingWriter(bare) as w:
        w.add_metadata("streamest.body", rec.metadata("streamest.body"))
        w.write_span({"/mss/frames": tel.frames}, tel.events)
    r = streamest.batch(bare)
    assert any("no housekeeping" in x for x in r["preprocessing"][0]["warnings"])
    assert r["counts"]["intervals"] == 11
    g = max(r["inertia"]["groups"], key=lambda g: g["intervals"])
    assert g["intervals"] >= 10  # the inertia needs only the gyros


def test_cli_batch_json(case_results, capsys):
    from streamest.cli import main

    _, _, path = case_results["case2"]
    assert main(["batch", str(path), "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["counts"]["intervals"] == 7
    assert main(["batch", str(path) + ".missing"]) == 2
    assert "file not found" in capsys.readouterr().err
