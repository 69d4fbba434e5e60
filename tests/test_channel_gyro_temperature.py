"""The housekeeping channel gyro_temperature_degC: one entry of channels.py, its field in the
MAVLink dialect, and the simulator's model of it; every stage takes it from the table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import streamest
from streamest.config.body import load_body
from streamest.config.builtin import builtin_path
from streamest.preprocess import context, hk_dynamics, housekeeping
from streamest.telemetry.mavlink import codec
from streamest.telemetry.mavlink.link import parse, parser
from streamest.telemetry.mcap_io import Recording
from streamest.workflows.diagnosis import dictionary
from streamest.workflows.diagnosis.paths.innovations import _present

CH = "gyro_temperature_degC"
OLDER = Path(__file__).resolve().parents[1] / "replay" / "batch_case1" / "recording.mcap"  # made before the channel


@pytest.fixture(scope="module")
def with_gyro_block(tmp_path_factory):
    """Two minutes of the steady scenario from a world whose unit telemeters its gyro block's temperature
    (the built-in Sloshsat world does not: the paper's housekeeping has no such channel)."""
    folder = tmp_path_factory.mktemp("gyro_block")
    world = folder / "world.toml"
    text = builtin_path("sloshsat_sim.toml").read_text().replace('body = "sloshsat.toml"', f'body = "{builtin_path("sloshsat.toml")}"')
    world.write_text(text + "\n[gyro_block]\n")
    path = folder / "steady.mcap"
    streamest.simulate("steady", path, hours=120 / 3600, seed=5, world=world)
    return path


def test_the_simulator_telemeters_it_warming_after_switch_on(with_gyro_block, steady_recording):
    ref = Recording(steady_recording).read()
    tel = Recording(with_gyro_block).read()
    hk = tel.housekeeping
    assert getattr(hk, CH).dtype == np.float32
    g = getattr(hk, CH).astype(float)
    assert np.all(np.isfinite(g))
    # the world's gyro block: from 13 degC toward 26 degC with a 600 s heating time, so 2.4 degC in
    # the recording's two minutes (the 0.01 degC readout noise is far below that)
    assert 12.5 < g[0] < 14.0 and 2.0 < g[-1] - g[0] < 3.0, (g[0], g[-1])
    # a world without it: nan, and every frame and earlier channel of the seed as with it (its own noise stream)
    assert np.all(np.isnan(getattr(ref.housekeeping, CH)))
    assert np.array_equal(tel.frames.accel_counts, ref.frames.accel_counts)
    assert np.array_equal(hk.box_temperature_degC, ref.housekeeping.box_temperature_degC)


def test_a_recording_made_before_it_reads_it_as_nan_and_the_rest_as_before():
    hk = Recording(OLDER).read(0.0, 60.0).housekeeping
    assert np.all(np.isnan(getattr(hk, CH))) and np.all(np.isfinite(hk.box_temperature_degC))


def test_the_link_carries_it(with_gyro_block):
    tel = Recording(with_gyro_block).read(end_s=3.0)
    tx, rx, msgs = parser(), parser(), []
    for r in tel.records():
        m, _left = parse(rx, codec.encode_record(tx, r), datagram=True)
        msgs += m
    dec = codec.decode_messages(msgs, len(tel.accel_names))
    assert np.array_equal(np.array([getattr(h, CH) for h in dec.housekeeping], np.float32), getattr(tel.housekeeping, CH))


def test_the_context_the_dynamics_and_the_tracer_have_it(with_gyro_block):
    body = load_body()
    hk = Recording(with_gyro_block).read().housekeeping
    n, m = len(hk), body.n_accel
    rows = housekeeping.rows(hk, np.zeros(n), np.zeros((n, m)), hk_dynamics.HkDynamics())
    ctx = context.from_rows(rows, body)
    np.testing.assert_array_equal(getattr(ctx, CH)[:, 0], getattr(hk, CH).astype(float))
    dyn = ctx.housekeeping_dynamics
    assert {f"{CH}_rate", f"{CH}_lag60s", f"{CH}_lag1200s"} <= set(dyn)
    # the tracer's dictionary: its value, rate and lags, for the accelerometers and the gyros
    for target in ("accel", "gyro"):
        assert {CH, f"{CH}_rate", f"{CH}_lag300s"} <= set(dictionary.signals(target, tuple(body.accel_names)))
    # a recording without it offers none of its signals as candidates (nan throughout)
    names = [CH, "box_temperature_degC"]
    V = np.stack([np.full((5, 6), np.nan), np.ones((5, 6))], axis=2)
    kept, _V = _present(names, V)
    assert kept == ["box_temperature_degC"]
