"""The EKF over simulated recordings: consistent against the truth, robust to bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

import streamest
from streamest.telemetry.mcap_io import Recording, RecordingWriter


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    path = tmp_path_factory.mktemp("ekf") / "case1.mcap"
    streamest.simulate("case1", path)
    out = path.with_name("est.mcap")
    return streamest.replay(path, out), path, out


@pytest.mark.boundscheck
def test_final_state_is_consistent_with_truth(case1):
    r, _, _ = case1
    # Every checked state within 3 sigma of the truth: the filter is not confidently wrong.
    for name, c in r["truth_check"].items():
        assert np.all(np.abs(c["z"]) < 3.0), (name, c)
    # NIS of consistent innovations is 1; the 1/3 s means of low-passed noise are nearly independent.
    for sensor, nis in r["nis"].items():
        assert 0.7 < nis < 1.3, (sensor, nis)
    a = r["final"]["inertia_ratios"]["A_over_C"]
    assert a["sigma"] < 2e-3  # the nutation carries the inertia information
    # At one spin rate bias, c.m. across the spin and scale are degenerate: the result says so.
    assert "accel_scale.X3" in r["not_yet_observed"]
    assert "inertia_ratios.A_over_C" not in r["not_yet_observed"]


@pytest.mark.boundscheck
def test_estimate_recording(case1):
    r, _, out = case1
    rec = Recording(out)
    topics = rec.topics
    assert "/estimate/rate_rad_s" in topics and "/estimate/innovations" in topics
    ser, _ = rec.read_series(["/estimate/rate_rad_s"])
    s = ser["/estimate/rate_rad_s"]
    assert s.accel_names == ("rate_rad_s[x]", "rate_rad_s[y]", "rate_rad_s[z]")
    assert len(s) == pytest.approx(4500, abs=3)  # ~1 Hz over 4500 s, one sample per message
    np.testing.assert_allclose(s.value[-1], r["final"]["rate_rad_s"]["value"], atol=1e-4)
    json.dumps(r, allow_nan=False)


@pytest.mark.boundscheck
def test_bad_input_is_counted_not_fatal(tmp_path):
    """Duplicated and out-of-order packets, a housekeeping stream that stops, a gap: no NaN."""
    path = tmp_path / "steady.mcap"
    streamest.simulate("steady", path, hours=0.3)
    rec = Recording(path)
    tel = rec.read()
    f, hk = tel.frames, tel.housekeeping
    bad = tmp_path / "bad.mcap"
    keep = (f.t_s < 400) | (f.t_s >= 430)  # a 30 s gap
    with RecordingWriter(bad) as w:
        w.add_metadata("streamest.body", rec.metadata("streamest.body"))
        frames = f.take(keep)
        msgs = w.packets("/mss/frames", frames)
        msgs += msgs[100:110]  # duplicated packets
        w.write_messages(msgs)
        w.write_span({"/mss/housekeeping": hk.take(hk.t_s < 600)}, tel.events)  # housekeeping stops at 600 s
    r = streamest.replay(bad)
    assert r["duplicates_dropped"] == 10 * 30
    assert r["frames"] == int(keep.sum())
    for v in r["final"].values():
        vals = [v["value"]] if "value" in v else [e["value"] for e in v.values()]
        assert np.all(np.isfinite(np.array(vals, float)))


def test_cli_replay_json(case1, capsys):
    from streamest.cli import main

    _, path, _ = case1
    assert main(["replay", str(path), "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"frames", "rejected", "nis", "final", "truth_check"} <= set(d)
    assert set(d["final"]["inertia_ratios"]) == {"A_over_C", "B_over_C"}


def test_small_monte_carlo_nees(tmp_path):
    # Four seeds of 40 min of `steady`, each world's calibration errors drawn from the filter's
    # prior: the NEES summed over seeds is chi2 with 4 x 23 dof; 99 % bounds [60, 130].
    from scipy.stats import chi2

    from streamest.workflows.consistency import drawn_world, nees

    total, dof = 0.0, 0
    for seed in range(1, 5):
        path = tmp_path / f"steady_{seed}.mcap"
        streamest.simulate("steady", path, hours=40 / 60, seed=seed, world=drawn_world(seed, tmp_path))
        v, d, nis, *_ = nees(path)
        total += v
        dof += d
        assert np.all((nis > 0.75) & (nis < 1.2)), nis
    lo, hi = chi2.ppf([0.005, 0.995], dof)
    assert lo < total < hi, (total, dof, lo, hi)


def test_result_does_not_depend_on_how_the_telemetry_is_cut(pass_recording):
    # The same frames, housekeeping and events fed in ~3000 random spans (down to one frame; a
    # live link delivers packets, a file delivers chunks) give the replay's state bit for bit:
    # averaging blocks, the accelerometers' lag, a firing's lead and the causal housekeeping
    # regressors carry over between spans. The pass has a firing and an 8 s gap. (A new pass after
    # a long gap is in tests/test_monitor.py::test_link_loss_and_gap_then_resume.)
    from streamest.spec.model_file import load_model
    from streamest.ekf.replay import replay
    from streamest.ekf.state import EkfRun, initial_state
    from streamest.ekf.step import finish, run_span
    from streamest.telemetry.frames import Telemetry

    ref = replay(pass_recording)
    rec = Recording(pass_recording)
    body = rec.body()
    model = load_model(body, None)
    tel = Telemetry.concat([s for _, s in rec.chunk_spans()], body.accel_names)
    t = tel.frames.t_ns
    cuts = np.sort(np.random.default_rng(7).choice(t[1:], size=3000, replace=False))
    g0 = tel.frames.gyro_rad_s[:30].astype(float).mean(axis=0) @ np.linalg.pinv(body.gyro.axes).T
    run = EkfRun(model, body, *initial_state(model, body, g0))
    for a, b in zip([None, *cuts], [*cuts, None]):
        run_span(run, tel.between(None if a is None else int(a), None if b is None else int(b)))
    finish(run)
    assert run.frames == ref.frames == len(t)
    assert np.array_equal(run.x, ref.x) and np.array_equal(run.P, ref.P)
    assert np.array_equal(run.stats, ref.stats)
    # ... and the estimates it publishes: the same samples at the same times (outputs go by
    # absolute block number, not by span)
    assert np.array_equal(np.concatenate(run.trace_t), np.concatenate(ref.trace_t))
    assert np.array_equal(np.concatenate(run.trace_x), np.concatenate(ref.trace_x))
