"""The simulator: determinism, noise levels, the liquid, HPT, power, and the scenarios' shape."""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest.model.inertia import principal_axes
from streamest.preprocess.pass_summary import spin_plateaus
from streamest.sim.scenario import load_scenario
from streamest.sim.simulator import Simulator
from streamest.sim.world import load_world
from streamest.telemetry.mcap_io import Recording



def test_same_seed_same_data_whatever_the_chunking(tmp_path):
    sc = load_scenario("steady").truncated(0.05)
    w = load_world()
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    Simulator(sc, w, seed=3, chunk_s=600).run(a)
    Simulator(sc, w, seed=3, chunk_s=37).run(b)
    fa, fb = Recording(a).read(), Recording(b).read()
    assert np.array_equal(fa.frames.accel_counts, fb.frames.accel_counts)
    assert np.array_equal(fa.frames.gyro_rad_s, fb.frames.gyro_rad_s)
    assert np.array_equal(fa.housekeeping.hpt_bar, fb.housekeeping.hpt_bar)
    Simulator(sc, w, seed=4).run(b)
    assert not np.array_equal(fa.frames.accel_counts, Recording(b).read().frames.accel_counts)


def test_noise_levels(steady_recording, body):
    """White noise ~1e-4 m/s^2 rms at 30 Hz after the low-pass; gyro noise ~5e-4 rad/s."""
    rec = Recording(steady_recording)
    tel, truth = rec.read(), rec.read_truth()
    late = tel.frames.t_s > 60  # past the switch-on transient
    a = tel.frames.accel_counts[late] * body.stack("counts_to_m_s2")
    # First differences remove the slow signal; the low-passed noise is correlated, so compare with
    # the differences of the noise model alone. Differences beyond 20 sigma (telemetry spikes) are dropped.
    from streamest.model.sensor_output import LowPass, lowpass_noise_gain

    f = LowPass(3.0, 30.0, 1, 2)
    z = f(np.random.default_rng(0).standard_normal((200000, 1)) * 1e-4 / lowpass_noise_gain(3.0, 30.0, 2))
    expected_diff = np.std(np.diff(z[1000:, 0]))

    def robust_std(x):
        return np.std(x[np.abs(x) < 20 * expected_diff])

    for j in range(body.n_accel):
        # 10 %: quantisation (one count, 9e-6 m/s^2) adds in quadrature to 4.8e-5; 3000 samples.
        assert robust_std(np.diff(a[:, j])) == pytest.approx(expected_diff, rel=0.1)
    kin = truth["/truth/kinematics"]
    true_rate = kin.rate_rad_s[np.isin(kin.t_ns, tel.frames.t_ns)] @ body.gyro.axes.T
    g_err = tel.frames.gyro_rad_s - true_rate
    g_err -= g_err.mean(axis=0)  # bias and the tiny scale error
    np.testing.assert_allclose(g_err.std(axis=0), body.gyro.noise_rad_s, rtol=0.05)


def test_counts_saturate_at_the_range(tmp_path, body):
    # At 1 rad/s the X and Z sensors, ~0.3 m from the axis, exceed +-30 mg (0.294 m/s^2).
    sc = load_scenario("steady").truncated(0.01)
    from dataclasses import replace

    sc = replace(sc, passes=(replace(sc.passes[0], spin_rad_s=1.0),))
    p = tmp_path / "sat.mcap"
    Simulator(sc, load_world(), seed=1).run(p)
    counts = Recording(p).read().frames.accel_counts
    assert np.abs(counts).max() == 32767
    assert np.abs(counts).max(axis=0)[body.accel_index("Y1")] < 32767  # Y sensors see little


def test_pass_has_plateaus_transients_and_a_gap(pass_recording):
    d = streamest.info(pass_recording)
    assert d["has_truth"] and d["sample_rate_hz"] == 30.0
    assert d["topics"]["/mss/frames"]["rate_hz"] == pytest.approx(30.0)
    assert d["topics"]["/mss/housekeeping"]["rate_hz"] == pytest.approx(3.0)
    expected_gap = {"start_s": 5000.0, "end_s": 5008.0, "duration_s": 8.0, "missing_samples": 240}
    assert d["gaps"] == [expected_gap]
    assert d["covered_s"] == pytest.approx(5100 - 8)
    tel = Recording(pass_recording).read()
    plateaus = spin_plateaus(tel.frames.t_s, tel.frames.gyro_rad_s)
    spins = [p["spin_rad_s"] for p in plateaus]
    assert spins[0] == pytest.approx(0.13, abs=0.005) and spins[-1] == pytest.approx(0.30, abs=0.005)
    assert sum(e.kind == "thruster" for e in tel.events) >= 2


def test_liquid_cm_follows_spin_and_sloshes(pass_recording, world):
    truth = Recording(pass_recording).read_truth()["/truth/state"]
    t, cm, spin = truth.t_s, truth.cm_m, truth.spin_rad_s
    before = (t > 2000) & (t < 2650)
    after = (t > 4000) & (t < 4900)
    # Fig. 7: the c.m. moves with the spin rate squared (quasi-static, after the lag).
    d_w2 = np.mean(spin[after] ** 2) - np.mean(spin[before] ** 2)
    expected = world.cm_spin_shift_m_per_rad2_s2 * d_w2
    np.testing.assert_allclose(cm[after].mean(0) - cm[before].mean(0), expected, rtol=0.05, atol=2e-5)
    # After the manoeuvre at 2700 s: a ~60 s slosh in the c.m., damped within ~5 oscillations.
    tr = (t > 2720) & (t < 3300)
    x = cm[tr, 0] - np.polyval(np.polyfit(t[tr], cm[tr, 0], 3), t[tr])
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    freqs = np.fft.rfftfreq(len(x), 1.0)
    assert 1 / freqs[np.argmax(spec[1:]) + 1] == pytest.approx(world.slosh_period_s, rel=0.15)
    early = np.abs(x[(t[tr] > 2720) & (t[tr] < 2840)]).max()
    late = np.abs(x[(t[tr] > 3050) & (t[tr] < 3300)]).max()
    assert late < 0.2 * early


def test_tank_opening_hpt_jump_and_exhaustion(tmp_path, world):
    """Tank B opens at 12600 s: HPT jumps to 440 bar, then decays to exhaustion over ~35 h."""
    p = tmp_path / "tank.mcap"
    streamest.simulate("pass", p, hours=4.0)
    hk = Recording(p).read().housekeeping
    t, h = hk.t_s, hk.hpt_bar
    assert h[t < 12590].max() < 5
    just_after = h[(t > 12605) & (t < 12700)].mean()
    assert just_after == pytest.approx(440, rel=0.02)
    assert h[t > 14300].mean() < just_after  # decaying
    rate_bar_per_h = (h[(t > 12605) & (t < 12700)].mean() - h[t > 14300].mean()) / ((14350 - 12650) / 3600)
    # Linear-ish decay to zero over ~35 h: 440 / 35 = 12.6 bar/h (within a factor of 2).
    assert 6 < rate_bar_per_h < 25


def test_bus_voltage_dips_once_per_revolution(steady_recording):
    hk = Recording(steady_recording).read().housekeeping
    v = hk.bus_voltage_V.astype(float)
    v = v - v.mean()
    spec = np.abs(np.fft.rfft(v * np.hanning(len(v))))
    freqs = np.fft.rfftfreq(len(v), 1 / 3.0)
    f_peak = freqs[np.argmax(spec[1:]) + 1]
    assert f_peak == pytest.approx(0.2 / (2 * np.pi), rel=0.15)  # spin 0.2 rad/s


def test_switch_on_heating(steady_recording):
    hk = Recording(steady_recording).read().housekeeping
    T = hk.accel_temperature_degC.astype(float)
    t = hk.t_s
    assert np.all(T[t > 100].mean(0) > T[t < 10].mean(0) + 0.5)  # still warming after switch-on


def test_truth_metadata(steady_recording, world):
    md = Recording(steady_recording).metadata("streamest.simulation")
    for key in ("scenario", "seed", "inertia_kg_m2", "effects", "accel_errors"):
        assert key in md
    assert md["scenario"] == "steady" and md["seed"] == 5
    np.testing.assert_allclose(md["inertia_kg_m2"], world.inertia_kg_m2)
    assert set(md["accel_errors"]) == {"Y1", "Z2", "X3", "Z4", "X5", "Y6"}
    assert set(md["accel_errors"]["X3"]) == {"bias", "temperature", "box_temperature", "hpt", "scale"}


def test_case1_matches_the_paper(tmp_path):
    """case1: spin near -0.16 rad/s, HPT 83 bar, nutation decaying from ~3e-3 to ~3.7e-4 rad/s."""
    p = tmp_path / "case1.mcap"
    streamest.simulate("case1", p)
    rec = Recording(p)
    md = rec.metadata("streamest.simulation")
    J = np.array(md["inertia_kg_m2"])
    assert J[0, 0] == 11.049
    pr = principal_axes(J)
    kin = rec.read_truth()["/truth/kinematics"]
    wp = kin.rate_rad_s @ pr.axes
    t = kin.t_s
    assert wp[:, 2].mean() == pytest.approx(-0.160, abs=0.003)

    def nutation(sel):  # radius of the nutation circle about the torque-shifted centre
        return np.sqrt(wp[sel, 0].var() + wp[sel, 1].var())

    assert nutation((t > 550) & (t < 650)) == pytest.approx(3.0e-3, rel=0.1)
    assert nutation(t > 4300) == pytest.approx(3.7e-4, rel=0.1)
    hk = rec.read().housekeeping
    assert hk.hpt_bar.mean() == pytest.approx(83, abs=1.0)
