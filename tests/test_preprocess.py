"""Preprocessing: Eq. 1 conversion, spikes, voltage dips, smoothing, switch-on, missing housekeeping."""

from __future__ import annotations

import numpy as np
import pytest

from streamest.preprocess import dips, smooth, spikes
from streamest.sim.world import load_world
from streamest.preprocess.pipeline import preprocess
from streamest.telemetry.frames import Series, Telemetry
from streamest.telemetry.mcap_io import Recording


def test_spikes_found_and_bridged():
    rng = np.random.default_rng(0)
    t = np.arange(3000) / 30.0
    a = 0.01 * np.sin(0.1 * t)[:, None] + 1e-4 * rng.standard_normal((3000, 2))
    a[500, 0] = 0.2
    a[1700, 1] = -0.15
    # A manoeuvre-like step is not a spike (the running median keeps it).
    a[2000:, 0] += 0.01
    bad = spikes.find_spikes(a, np.array([1e-4, 1e-4]))
    assert set(zip(*np.nonzero(bad))) == {(500, 0), (1700, 1)}
    fixed = spikes.bridge(a, bad, t)
    assert abs(fixed[500, 0] - 0.5 * (a[499, 0] + a[501, 0])) < 1e-12


def test_dip_shift_is_estimated_and_removed():
    """A shift of k per volt during once-per-revolution dips: k recovered, the dips gone."""
    rng = np.random.default_rng(1)
    fs = 30.0
    t = np.arange(int(3000 * fs)) / fs
    t_hk = t[::10]
    dip = np.where((t_hk % 31.4) < 10.0, 1.2, 0.0)
    v = 28.0 - dip + 0.01 * rng.standard_normal(len(t_hk))
    hk = Series("Housekeeping", {"t_ns": (t_hk * 1e9).astype(np.int64),
                                 "accel_temperature_degC": np.full((len(t_hk), 2), 20.0, np.float32),
                                 "box_temperature_degC": np.full(len(t_hk), 20.0, np.float32),
                                 "hpt_bar": np.zeros(len(t_hk), np.float32),
                                 "bus_voltage_V": v.astype(np.float32)}, ("A", "B"))
    k_true = np.array([2.0e-5, -3.0e-5])  # A drops during a dip, B rises (the sign convention: a drop is positive)
    a = 0.02 - np.outer(np.interp(t, t_hk, dip), k_true) + 1e-4 * rng.standard_normal((len(t), 2))
    fixed, summary = dips.correct(a, t, hk)
    assert summary.dips >= 90
    # Each 10 s dip gives k to ~9e-6 per V (1e-4 m/s^2 white noise); the median of ~95 dips to
    # 1.2e-6 per V: 4e-6 is over 3 sigma.
    np.testing.assert_allclose(summary.shift_m_s2_per_V, k_true, atol=4e-6)
    inside = np.interp(t, t_hk, dip) > 1.0
    assert abs(fixed[inside].mean() - fixed[~inside].mean()) < 2e-6


def test_hamming_smoothing():
    rng = np.random.default_rng(2)
    x = 0.5 + rng.standard_normal((20000, 1))
    y = smooth.hamming(x)
    w = np.hamming(64)
    w /= w.sum()
    # White noise is reduced by sqrt(sum w^2); a constant is kept.
    assert np.std(y[100:-100]) == pytest.approx(np.sqrt(np.sum(w ** 2)), rel=0.05)
    assert smooth.hamming(np.full((200, 1), 3.0))[:, 0] == pytest.approx(3.0)


def test_pipeline_on_a_recording(pass_recording, body):
    rec = Recording(pass_recording)
    tel = rec.read(0, 2600)
    p = preprocess(tel, body)
    truth = rec.read_truth(600, 2600)["/truth/state"]  # past the switch-on transient, before the manoeuvre
    i = np.searchsorted(p.t_s, truth.t_s)
    # After Eq. 1 the outputs equal the true readings plus the in-flight errors, to the noise
    # (smoothed: 2e-5 m/s^2 per sample) and the 0.07 s filter delay.
    err = p.smoothed_m_s2[i] - (truth.accel_nominal_m_s2 + truth.accel_error_m_s2)
    assert np.abs(err.mean(axis=0)).max() < 3e-6
    assert p.report.switch_on_excluded_samples == 500 * 30
    assert not p.usable[: 500 * 30].any() and p.usable[500 * 30:].all()
    assert p.report.temperatures_from_housekeeping
    assert sum(p.report.spikes.values()) + sum(p.report.saturated.values()) > 0
    # The dip shift in the report has the world file's sign (docs/ICD.md: k > 0, the reading drops)
    # and size: the median of ~50 dips gives k to ~1.5e-6 per V, so 6e-6 is 4 sigma.
    world = load_world(None, body)
    k_world = np.array([a.dip_shift_m_s2_per_V for a in world.accel])
    k = np.array([p.report.dip_shift_m_s2_per_V[n] for n in body.accel_names])
    assert p.report.dips > 40
    np.testing.assert_allclose(k, k_world, atol=6e-6)


def test_missing_housekeeping_is_reported(steady_recording, body):
    tel = Recording(steady_recording).read()
    bare = Telemetry(tel.frames, Series.empty("Housekeeping", tel.accel_names), tel.events)
    p = preprocess(bare, body)
    assert not p.report.temperatures_from_housekeeping
    assert any("no housekeeping" in w for w in p.report.warnings)
    assert np.isfinite(p.accel_m_s2).all()


def test_causal_dip_deficit_is_the_dip_without_the_drift_and_streams():
    from streamest.preprocess.dips import causal_deficit

    rng = np.random.default_rng(7)
    t = np.arange(0, 3600, 1 / 3)
    period = 2 * np.pi / 0.1  # a dip on a third of each revolution at 0.1 rad/s
    dip = np.where((t % period) < period / 3, 1.2, 0.0)
    drift = 0.4 * np.sin(2 * np.pi * t / 20000)
    v = 28.0 + drift - dip + rng.normal(0, 0.01, len(t))
    whole, _ = causal_deficit(t, v)
    settled = t > 300  # after the first baseline window
    # The deficit is the dip: the drift (0.2 V over the hour) stays out, the noise lifts the
    # baseline by about one noise sigma over a 3 s mean maximum.
    err = whole[settled] - dip[settled]
    assert abs(np.median(err)) < 0.03 and np.percentile(np.abs(err), 99) < 0.06
    # Span by span with the carried tail: the same numbers (it never looks ahead).
    parts, hist = [], None
    for a in range(0, len(t), 1000):
        d, hist = causal_deficit(t[a:a + 1000], v[a:a + 1000], hist)
        parts.append(d)
    np.testing.assert_allclose(np.concatenate(parts), whole, atol=1e-9)  # running sums: round-off only


def test_sun_azimuth_from_dips_and_gyros_follows_the_truth_and_streams(pass_recording, body, world):
    # The revolution phase that once-per-revolution effects are regressed on, from telemetry
    # alone, against the truth attitude: 0.03 rad rms allows for the 3 Hz housekeeping's timing
    # of each dip's edges (0.33 s at 0.13-0.30 rad/s: up to 0.05 rad per edge) and the nutation.
    from streamest.model.attitude import sun_azimuth_rad
    from streamest.preprocess import revolution_phase as rp

    rec = Recording(pass_recording)
    tel, st = rec.read(), rec.read_truth()["/truth/state"]
    hk, f = tel.housekeeping, tel.frames
    deficit, _ = dips.causal_deficit(hk.t_s, hk.bus_voltage_V)
    w_y = (f.gyro_rad_s.astype(float) @ np.linalg.pinv(body.gyro.axes).T)[:, 1]
    whole = rp.causal_sun_azimuth(f.t_s, w_y, hk.t_s, deficit, rp.PhaseTracker())
    truth = np.interp(f.t_s, st.t_s, np.unwrap(sun_azimuth_rad(st.attitude_wxyz, world.sun_direction_inertial)))
    err = np.angle(np.exp(1j * (whole - truth)))
    known = np.isfinite(whole)
    inside = f.t_s <= st.t_s[-1]  # the truth is sampled at 1 Hz
    period_s = 2 * np.pi / 0.13
    first = f.t_s[known][0]
    assert first < 1.2 * period_s  # from the first dip's end on
    assert known[f.t_s > first].mean() > 0.99
    assert np.sqrt(np.mean(err[known & inside] ** 2)) < 0.03 and np.abs(err[known & inside]).max() < 0.15
    # The 8 s gap at 5000 s loses the gyro angle: unknown until the next dip.
    after_gap = (f.t_s > 5008.0) & (f.t_s < 5010.0)
    assert after_gap.any() and not known[after_gap].any()
    # Span by span with the tracker carried: the same numbers (it never looks ahead).
    tr, parts = rp.PhaseTracker(), []
    for a in np.arange(0.0, f.t_s[-1] + 1, 47.0):
        sel, sh = (f.t_s >= a) & (f.t_s < a + 47.0), (hk.t_s >= a) & (hk.t_s < a + 47.0)
        parts.append(rp.causal_sun_azimuth(f.t_s[sel], w_y[sel], hk.t_s[sh], deficit[sh], tr))
    np.testing.assert_allclose(np.concatenate(parts), whole, atol=1e-9, equal_nan=True)


def test_a_valve_dip_between_sun_dips_is_not_taken_as_the_phase():
    # Sun dips every 2 pi / 0.2 s, and one 2 s valve dip a third of a turn after one of them.
    from streamest.preprocess import revolution_phase as rp

    w = 0.2
    period = 2 * np.pi / w
    t = np.arange(0, 1200, 1 / 3)
    alpha = np.pi - w * t  # the sun at -Z (pi) at t = 0, k period
    deficit = np.where(np.cos(alpha) < -0.5, 1.2, 0.0)
    valve = 3.4 * period + 0.33 * period
    deficit[(t >= valve) & (t < valve + 2.0)] += 1.5
    az = rp.causal_sun_azimuth(t, np.full(len(t), w), t, deficit, rp.PhaseTracker())
    ok = np.isfinite(az)
    err = np.angle(np.exp(1j * (az - alpha)))
    assert ok[t > 1.5 * period].all()
    assert np.abs(err[ok]).max() < 0.1


def test_switch_on_only_where_there_is_one(pass_recording, body):
    """Issue 21: the 500 s are withheld after an mss_on event, or where the temperatures show the
    heating; a recording that starts warm keeps them (the batch), or all but the 60 s the causal
    EKF needs to see it (the blocks)."""
    from dataclasses import replace

    from streamest.preprocess.blocks import BlockBuilder

    rec = Recording(pass_recording)
    warm = rec.read(1000, 2600)  # starts mid-pass: no event, the unit at its operating temperature
    assert not any(e.kind == "mss_on" for e in warm.events)
    p = preprocess(warm, body)
    assert p.report.switch_on_excluded_samples == 0 and p.usable.all()
    cold = replace(rec.read(0, 2600), events=[])  # the switch-on with its event lost: the data still says it
    assert preprocess(cold, body).report.switch_on_excluded_samples == 500 * 30

    def withheld_s(tel, spans):
        b = BlockBuilder(body, average_frames=10, switch_on_s=500.0, settle_s=600.0)
        t_last, out = np.nan, []
        edges = np.linspace(tel.frames.t_ns[0], tel.frames.t_ns[-1] + 1, spans + 1).astype(np.int64)
        for a, z in zip(edges[:-1], edges[1:]):
            blk = b.build(tel.between(int(a), int(z)), t_last)
            t_last = float(blk.frames.t_s[-1])
            out.append(blk.t_s[~blk.accel_ok.any(axis=1)])
        w = np.concatenate(out)
        return (w.max() - tel.frames.t_s[0]) if len(w) else 0.0

    # The causal rule: withheld while the first 60 s are seen, then released; the same however
    # the stream is cut into spans.
    assert withheld_s(warm, 1) == pytest.approx(60.0, abs=1.0)
    assert withheld_s(warm, 40) == pytest.approx(60.0, abs=1.0)
    assert withheld_s(cold, 40) == pytest.approx(500.0, abs=1.0)


def test_the_estimation_window_leaves_out_the_release_and_a_catch():
    from streamest.preprocess.free_flight import RELEASE_S, estimation_window_s

    assert estimation_window_s((1.0, 1.6), "end of log") == (1.0 + RELEASE_S, 1.6)
    assert estimation_window_s((1.0, 1.6), "residual above threshold") == (1.0 + RELEASE_S, 1.6 - RELEASE_S)
    short = (1.0, 1.0 + 2.5 * RELEASE_S)  # trimmed at both ends, under RELEASE_S would be left
    assert estimation_window_s(short, "residual above threshold") == short
    assert estimation_window_s(None, None) is None
