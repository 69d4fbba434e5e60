"""The residual-diagnosis loop on the batch path (issue 7, in progress): its test is calibrated,
an undeclared effect is found, named, measured, removed and handed to the EKF; clean data adds
nothing."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import streamest
from streamest.workflows.diagnosis import diagnose
from streamest.workflows.diagnosis.paths.batch_intervals import rss as _rss
from streamest.interval_method import global_fit
from streamest.interval_method.calibrate import calibrate
from streamest.interval_method.run import database

HOURS = 3.0  # the default run's passes: half the 6 h pass keeps the test run within its 10 min


@pytest.fixture(scope="module")
def bus_voltage_pass(tmp_path_factory):
    """The pass's first 3 h (plateaus 0.2, 0.3, 0.6 rad/s) with an undeclared bus-voltage bias on Z2
    (2e-4 m/s^2/V); the whole 6 h pass runs in benchmarks/bench_diagnose.py."""
    path = tmp_path_factory.mktemp("dg") / "pass_bv.mcap"
    streamest.simulate("pass", path, hours=HOURS, effects=["accel_bias_bus_voltage:Z2=2e-4"])
    return path


@pytest.mark.slow
def test_f_test_is_calibrated_on_noise_regressors(bus_voltage_pass):
    # Regressors of pure noise must not look like effects: F stays inside its own distribution.
    _p, db, body = database([bus_voltage_pass], None, lambda s: None)
    cal = calibrate(db, body)
    ivs = [iv for iv, s in zip(db, cal.solutions) if s.iterated]
    f0 = global_fit.fit(ivs, body)
    rss0, n, r0 = _rss(f0)
    rng = np.random.default_rng(11)
    for _ in range(3):
        f1 = global_fit.fit(ivs, body, extra={"noise": rng.normal(size=(len(ivs), body.n_accel))})
        rss1, _, r1 = _rss(f1)
        F = ((rss0 - rss1) / (r1 - r0)) / (rss1 / (n - r1))
        assert F < stats.f.isf(0.001, r1 - r0, n - r1), F


@pytest.mark.slow
def test_undeclared_bus_voltage_effect_is_found_named_and_removed(bus_voltage_pass, clean_result, tmp_path):
    r = streamest.diagnose(bus_voltage_pass, tmp_path / "dg")
    first = r["found"][0]
    assert first["effect"] == "accel_bias_bus_voltage" and first["sensors"] == ["Z2"], first
    c = first["coefficient"]["Z2"]
    assert abs(c["value"] - 2e-4) < 3 * c["sigma"], c  # the truth, within 3 sigma
    # Removed: Z2's residual falls to the floor of the same pass without the effect (same seed, same
    # noise), within 15 % (the intervals the loop uses differ a little with the effect in them).
    floor = clean_result["before"]["residual_rms_m_s2"]["Z2"]
    assert r["after"]["residual_rms_m_s2"]["Z2"] < 1.15 * floor < 0.6 * r["before"]["residual_rms_m_s2"]["Z2"], (
        r["after"]["residual_rms_m_s2"]["Z2"], floor, r["before"]["residual_rms_m_s2"]["Z2"])
    assert "replicated on even and odd intervals" in first["evidence"]
    # The model file declares the effect for the EKF, which then fits the truth better.
    model = (tmp_path / "dg" / "model.toml").read_text()
    assert '"accel_bias_bus_voltage"]' in model
    ekf = r["ekf"]
    assert ekf["after"]["truth_check_max_abs_z"]["accel_bias_m_s2"] < 0.5 * ekf["before"]["truth_check_max_abs_z"]["accel_bias_m_s2"]
    md = (tmp_path / "dg" / "report.md").read_text()
    assert f"{c['value']:.4e}" in md and (tmp_path / "dg" / "fig_accel_bias_bus_voltage.png").stat().st_size > 10_000


@pytest.fixture(scope="module")
def clean_result(tmp_path_factory):
    """The diagnosis of the same pass without any extra effect."""
    path = tmp_path_factory.mktemp("dg") / "pass.mcap"
    streamest.simulate("pass", path, hours=HOURS)
    return diagnose([path], workers=2)  # the two cores CI has, as streamest.diagnose would take


@pytest.mark.slow
def test_clean_pass_adds_nothing(clean_result):
    # No candidate survives (a_p^2 is significant for every sensor on clean data, but with
    # implausible magnitudes; see diagnosis/loop.py).
    assert clean_result["found"] == [], clean_result["found"]


@pytest.mark.grid
def test_two_undeclared_effects_are_both_found(tmp_path, clean_result):
    # accel_thermal_lag at the registry's 2e-2 m/s^2 per degC/s on every accelerometer, and the
    # bus-voltage bias on Z2: both found, every named sensor's coefficient within 3 sigma of the
    # truth, and the residuals after within 10 % of what the clean model gives on the clean pass
    # (Z2: 15 %, measured 12 %: its 10x bus-voltage bias also moves the preprocessing's pooled
    # dip shift, which the loop does not revisit).
    path = tmp_path / "pass_two.mcap"
    streamest.simulate("pass", path, effects=["accel_thermal_lag", "accel_bias_bus_voltage:Z2=2e-4"])
    r = diagnose([path])
    found = {f["effect"]: f for f in r["found"]}
    assert set(found) == {"accel_thermal_lag", "accel_bias_bus_voltage"}, list(found)
    # Found on both paths: the batch's sensors and coefficients. (The EKF names spin-plane sensors
    # too, at the realistic magnitude: the bus-voltage-like signal it sees on them in clean passes
    # as well, docs/method.md.)
    assert found["accel_bias_bus_voltage"]["path"] == "batch+ekf"
    assert found["accel_bias_bus_voltage"]["sensors"] == ["Z2"]
    assert "Z2" in found["accel_bias_bus_voltage"]["ekf_sensors"]
    assert len(found["accel_thermal_lag"]["sensors"]) >= 4
    for f in found.values():
        for s, c in f["coefficient"].items():
            assert "z_truth" not in c or abs(c["z_truth"]) < 3, (f["effect"], s, c)
    assert "z_truth" in found["accel_bias_bus_voltage"]["coefficient"]["Z2"]
    assert not r["indications"] and not r["unconfirmed"], (r["indications"], r["unconfirmed"])
    for s, v in clean_result["before"]["residual_rms_m_s2"].items():
        assert r["after"]["residual_rms_m_s2"][s] < (1.15 if s == "Z2" else 1.1) * v, (s, r["after"]["residual_rms_m_s2"][s], v)
