"""Each extra effect changes the output by the amount its parameter says.

Method: the same scenario and seed with and without the effect; the noise streams are the same,
so the difference of the raw outputs is the effect alone, seen through the 3 Hz low-pass, the
factory scale factor SF4 (within 0.2 % of 1) and the ADC (one count, 9e-6 m/s^2). The expected
change is built in the test from the truth and the physics, not from the effect registry.
Tolerances: the slope of measured on expected must be 1 within the stated fraction.
"""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest.model import kinematics
from streamest.sim import thermal
from streamest.telemetry.mcap_io import Recording

SECONDS = 300


def run(tmp_path_factory, scenario: str, effect: str | None, seed: int = 7):
    path = tmp_path_factory.mktemp("fx") / "run.mcap"
    streamest.simulate(scenario, path, hours=SECONDS / 3600, seed=seed, effects=[effect] if effect else [])
    rec = Recording(path)
    return rec.read(), rec.read_truth(), rec.metadata("streamest.simulation")


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    return run(tmp_path_factory, "steady", None)


def accel_delta_m_s2(tel, base, lsb):
    return (tel.frames.accel_counts.astype(float) - base.frames.accel_counts) * lsb


def slope(measured, expected) -> float:
    return float(np.sum(measured * expected) / np.sum(expected * expected))


def test_bus_voltage_bias(tmp_path_factory, baseline, body, world):
    k = 1e-3  # m/s^2 per V
    tel, _, meta = run(tmp_path_factory, "steady", f"accel_bias_bus_voltage={k}")
    base = baseline[0]
    assert meta["effects"]["accel_bias_bus_voltage"]["value"] == k
    hk = tel.housekeeping
    i = np.searchsorted(tel.frames.t_ns, hk.t_ns)
    d = accel_delta_m_s2(tel, base, body.stack("counts_to_m_s2"))[i]
    x = k * np.repeat((hk.bus_voltage_V.astype(float) - world.power["nominal_V"])[:, None], body.n_accel, 1)
    # 2 %: the low-pass rounds the once-per-revolution dip edges that the 3 Hz samples catch.
    for j in range(body.n_accel):
        assert slope(d[:, j], x[:, j]) == pytest.approx(1.0, abs=0.02)


def test_quadratic_scale_factor(tmp_path_factory, baseline, body):
    K2 = 0.5  # 1/(m/s^2)
    tel, truth, _ = run(tmp_path_factory, "steady", f"accel_scale_quadratic={K2}")
    st = truth["/truth/state"]
    i = np.searchsorted(tel.frames.t_ns, st.t_ns)
    d = accel_delta_m_s2(tel, baseline[0], body.stack("counts_to_m_s2"))[i]
    expected = K2 * st.accel_nominal_m_s2 ** 2
    loaded = np.abs(st.accel_nominal_m_s2).mean(axis=0) > 5e-3  # the X and Z sensors
    assert loaded.sum() == 4
    # 1 %: SF4 and the ADC (the change is 6e-5 m/s^2, seven counts).
    assert slope(d[:, loaded], expected[:, loaded]) == pytest.approx(1.0, abs=0.01)
    assert np.abs(d[:, ~loaded]).max() < 3 * 9e-6  # Y sensors: a^2 is tiny, the change below 3 counts


def test_thermal_lag_bias(tmp_path_factory, baseline, body, world):
    k = 0.02  # m/s^2 per degC/s
    tel, _, _ = run(tmp_path_factory, "steady", f"accel_thermal_lag={k}")
    t = tel.frames.t_s
    T, _ = thermal.accel_temperatures(t, 0.0, 0.0, world)
    T_rate = np.gradient(T, t, axis=0)  # numerically, not the model's analytic rate
    d = accel_delta_m_s2(tel, baseline[0], body.stack("counts_to_m_s2"))
    late = t > 2.0  # after the low-pass has settled on the switch-on step of dT/dt
    # 1 %: the low-pass delay (0.07 s) against a rate that decays over 100 s.
    for j in range(body.n_accel):
        assert slope(d[late, j], k * T_rate[late, j]) == pytest.approx(1.0, abs=0.01)


def test_misalignment_tilts_one_axis(tmp_path_factory, baseline, body):
    theta = 0.01  # rad
    tel, truth, meta = run(tmp_path_factory, "steady", f"accel_misalignment:X3={theta}")
    assert meta["effects"]["accel_misalignment"]["sensor"] == "X3"
    d = accel_delta_m_s2(tel, baseline[0], body.stack("counts_to_m_s2"))
    j = body.accel_index("X3")
    others = [m for m in range(body.n_accel) if m != j]
    assert np.all(d[:, others] == 0.0)  # exactly: only X3 is tilted
    st, kin = truth["/truth/state"], truth["/truth/kinematics"]
    ik = np.searchsorted(kin.t_ns, st.t_ns)
    f = kinematics.specific_force(body.stack("position_m")[j:j + 1], st.cm_m, kin.rate_rad_s[ik],
                                  kin.rate_dot_rad_s2[ik])[:, 0, :]
    # A small tilt of +X toward +Z adds theta times the specific force along Z.
    i = np.searchsorted(tel.frames.t_ns, st.t_ns)
    assert slope(d[i, j], theta * f[:, 2]) == pytest.approx(1.0, abs=0.01)


def test_gyro_scale(tmp_path_factory, baseline, body, world):
    k = 0.01
    tel, truth, _ = run(tmp_path_factory, "steady", f"gyro_scale={k}")
    kin = truth["/truth/kinematics"]
    true_rate = kin.rate_rad_s[np.isin(kin.t_ns, tel.frames.t_ns)] @ body.gyro.axes.T
    d = tel.frames.gyro_rad_s.astype(float) - baseline[0].frames.gyro_rad_s
    # Exact up to float32 telemetry rounding (2 ulp at 0.2 rad/s = 3e-8 rad/s).
    np.testing.assert_allclose(d, k * true_rate, atol=1e-7)


def test_gyro_scale_on_one_axis(tmp_path_factory, baseline):
    tel, _, _ = run(tmp_path_factory, "steady", "gyro_scale:GY=0.01")
    d = tel.frames.gyro_rad_s.astype(float) - baseline[0].frames.gyro_rad_s
    assert np.all(d[:, [0, 2]] == 0.0) and np.abs(d[:, 1]).max() > 1e-3


def test_time_varying_leak_torque(tmp_path_factory, world):
    """case1 leaks from t = 0: the extra torque about +Y grows as k t, and the spin follows."""
    k = 2e-3  # N m per hour
    base_truth = run(tmp_path_factory, "case1", None)[1]
    _, truth, _ = run(tmp_path_factory, "case1", f"leak_torque_time_varying={k}")
    st0, st = base_truth["/truth/state"], truth["/truth/state"]
    t = st.t_s
    dtau = st.torque_N_m - st0.torque_N_m
    np.testing.assert_allclose(dtau, np.outer(k * t / 3600, [0, 1, 0]), atol=1e-15)
    # The rate change: J dOmega' = dtau to first order, so dOmega = J^-1 [0, k t^2 / 7200, 0].
    kin0, kin = base_truth["/truth/kinematics"], truth["/truth/kinematics"]
    tk = kin.t_s
    dw = kin.rate_rad_s - kin0.rate_rad_s
    expected = (np.linalg.inv(world.inertia_kg_m2) @ np.array([0, 1, 0]))[None, :] * (k * tk ** 2 / 7200)[:, None]
    # 3 %: the gyroscopic coupling of the changed spin with the nutation, over 300 s.
    assert slope(dw[:, 1], expected[:, 1]) == pytest.approx(1.0, abs=0.03)


@pytest.mark.parametrize("effect, harmonic", [("accel_sun_heating", np.cos), ("accel_sun_heating_lagged", np.sin)])
def test_sun_heating_is_once_per_revolution_at_each_sensors_side(tmp_path_factory, baseline, body, world, effect,
                                                                   harmonic):
    # The bias follows the sun's azimuth in the spin plane (from the truth attitude) less the
    # azimuth of the sensor's side of the box (atan2(x, z) of its position, worked out here).
    from streamest.model.attitude import rotate_to_body

    amp = 1e-3  # m/s^2
    tel, truth, _ = run(tmp_path_factory, "steady", f"{effect}={amp}")
    st = truth["/truth/state"]
    i = np.searchsorted(tel.frames.t_ns, st.t_ns)
    d = accel_delta_m_s2(tel, baseline[0], body.stack("counts_to_m_s2"))[i]
    s = rotate_to_body(st.attitude_wxyz, world.sun_direction_inertial)
    sun = np.arctan2(s[:, 0], s[:, 2])
    r = body.stack("position_m")
    side = np.arctan2(r[:, 0], r[:, 2])
    assert np.ptp(np.unwrap(sun)) > 2 * np.pi  # more than a revolution in 300 s
    # 2 %: the 3 Hz low-pass's delay (0.07 s, 0.5 deg of phase at the steady spin), SF4 and the ADC.
    for j in range(body.n_accel):
        assert slope(d[:, j], amp * harmonic(sun - side[j])) == pytest.approx(1.0, abs=0.02)


def test_effect_specs_and_listing():
    from streamest import effects as fx

    names = {e["name"] for e in streamest.list_effects()}
    assert {"accel_bias_bus_voltage", "accel_scale_quadratic", "accel_thermal_lag", "accel_misalignment",
            "gyro_scale", "leak_torque_time_varying"} <= names
    spec = fx.parse_spec("accel_misalignment")
    assert spec.value == fx.get("accel_misalignment").default and spec.sensor is None
    assert fx.parse_spec("accel_scale_quadratic:Z2=1e-3") == fx.EffectSpec("accel_scale_quadratic", 1e-3, "Z2")
    with pytest.raises(ValueError, match="unknown effect 'nope'"):
        fx.parse_spec("nope")
    with pytest.raises(ValueError, match="whole body"):
        fx.parse_spec("leak_torque_time_varying:X3=1")
    with pytest.raises(ValueError, match="not a number"):
        fx.parse_spec("gyro_scale=big")
    with pytest.raises(ValueError, match="unknown sensor 'Q1'"):
        streamest.simulate("steady", "/nonexistent/never.mcap", hours=0.01, effects=["gyro_scale:Q1"])
