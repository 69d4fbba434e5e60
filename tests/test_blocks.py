"""The causal block builder (preprocess/blocks.py) that replay and the live monitor share."""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest.preprocess.blocks import BlockBuilder
from streamest.telemetry.frames import Event, Telemetry
from streamest.telemetry.mcap_io import Recording


@pytest.fixture(scope="module")
def twelve_minutes(tmp_path_factory):
    path = tmp_path_factory.mktemp("blocks") / "steady.mcap"
    streamest.simulate("steady", path, hours=720 / 3600, seed=4)
    return path


def _builder(body):
    return BlockBuilder(body, average_frames=10, switch_on_s=500.0, settle_s=600.0)


def test_blocks_do_not_depend_on_where_the_stream_is_cut(steady_recording, body):
    # One span, or the same telemetry in spans cut mid-block: the blocks of complete spans are the
    # same (what a cut cannot complete waits in the caller's held-back tail, as replay does).
    tel = Recording(steady_recording).read(0.0, 120.0)
    whole = _builder(body).build(tel, np.nan)
    b = _builder(body)
    cut_ns = int(tel.frames.t_ns[0] + 60e9)  # a block boundary: counters are multiples of 10 at whole seconds
    first = b.build(tel.between(None, cut_ns), np.nan)
    second = b.build(tel.between(cut_ns, None), float(first.frames.t_s[-1]),
                     None, None)
    assert len(first.t_s) + len(second.t_s) == len(whole.t_s)
    for name in ("t_s", "gyro_rad_s", "gyro_ok", "boost", "freeze", "block"):
        np.testing.assert_array_equal(np.concatenate([getattr(first, name), getattr(second, name)]),
                                      getattr(whole, name), err_msg=name)
    # The accelerometers of the first span's last lag frames need the next span's counts (lookahead).
    n = len(first.t_s) - 1
    np.testing.assert_array_equal(first.accel_m_s2[:n], whole.accel_m_s2[:n])


def test_switch_on_withholds_the_accelerometers_and_duplicates_are_counted(twelve_minutes, body):
    tel = Recording(twelve_minutes).read(0.0, 720.0)
    b = _builder(body)
    blocks = b.build(tel, np.nan)
    on = blocks.t_s < tel.frames.t_s[0] + 500.0  # a pass's first frame is a switch-on
    assert 0 < on.sum() < len(on)
    assert not blocks.accel_ok[on].any() and blocks.freeze[on].all()
    assert blocks.accel_ok[~on].all() and not blocks.freeze[~on].any()
    # An mss_on event later restarts the withholding; frames at or before the last one filtered
    # are dropped and counted.
    t_on = float(tel.frames.t_s[0] + 600.0)
    again = Telemetry(tel.frames, tel.housekeeping, [Event(int(t_on * 1e9), "mss_on", "")])
    later = _builder(body).build(again, float(tel.frames.t_s[99]))
    assert later.restarted is False
    assert _builder(body).duplicates == 0
    bb = _builder(body)
    bb.build(again, float(tel.frames.t_s[99]))
    assert bb.duplicates == 100
    after = later.t_s >= t_on
    assert after.any() and not later.accel_ok[after].any() and later.accel_ok[(later.t_s > 510.0) & ~after].all()
