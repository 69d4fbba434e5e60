"""MCAP recordings: exact round trip, time ranges, time order, truncation, flushing, ecosystem readers."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from streamest.telemetry.frames import Event, FrameView, HousekeepingView, Series, Telemetry
from streamest.telemetry.mcap_io import Recording, RecordingError, RecordingWriter, RecoveryWarning

NAMES = ("Y1", "Z2", "X3", "Z4", "X5", "Y6")


def synthetic(seconds: int = 20, fs: int = 30, seed: int = 0, t0_s: float = 0.0) -> Telemetry:
    """Random telemetry with every field exercised, including extreme values."""
    rng = np.random.default_rng(seed)
    n = seconds * fs
    k = np.arange(n) + int(t0_s * fs)
    t_ns = (k.astype(np.int64) * 1_000_000_000) // fs
    counts = rng.integers(-32767, 32768, (n, 6), dtype=np.int32)
    counts[0] = [-32767, 32767, 0, -1, 1, 12345]
    gyro = rng.normal(0, 0.3, (n, 3)).astype(np.float32)
    frames = Series("MssFrames", {"t_ns": t_ns, "counter": k.astype(np.uint32), "accel_counts": counts,
                                  "gyro_rad_s": gyro}, NAMES)
    hi = np.arange(0, n, 10)
    hk = Series("Housekeeping", {
        "t_ns": t_ns[hi], "accel_temperature_degC": rng.normal(20, 5, (len(hi), 6)).astype(np.float32),
        "box_temperature_degC": rng.normal(18, 1, len(hi)).astype(np.float32),
        "hpt_bar": rng.uniform(0, 440, len(hi)).astype(np.float32),
        "bus_voltage_V": rng.normal(28, 0.5, len(hi)).astype(np.float32)}, NAMES)
    events = [Event(int(t_ns[5]), "thruster", "Z2-Z3", duration_s=0.5),
              Event(int(t_ns[n // 2]), "tank_open", "B", value=440.0, text="tank B")]
    return Telemetry(frames, hk, events)


def write(path, tel: Telemetry, **kw) -> None:
    with RecordingWriter(path, **kw) as w:
        w.add_metadata("streamest.test", {"answer": 42})
        w.write_span({"/mss/frames": tel.frames, "/mss/housekeeping": tel.housekeeping}, tel.events)


def assert_series_equal(a: Series, b: Series) -> None:
    assert a.kind == b.kind and a.accel_names == b.accel_names and len(a) == len(b)
    for name, col in a.columns.items():
        other = b.columns[name]
        assert other.dtype == col.dtype, name
        assert np.array_equal(other, col, equal_nan=col.dtype.kind == "f"), name  # a channel not given: nan


def test_round_trip_is_exact(tmp_path):
    tel = synthetic()
    path = tmp_path / "rt.mcap"
    write(path, tel)
    rec = Recording(path)
    assert rec.complete
    back = rec.read()
    assert_series_equal(tel.frames, back.frames)
    assert_series_equal(tel.housekeeping, back.housekeeping)
    assert back.events == tel.events
    assert rec.metadata("streamest.test") == {"answer": 42}
    assert rec.topics == ["/mss/events", "/mss/frames", "/mss/housekeeping"]
    assert not rec.has_truth


def test_time_range_selection_and_spans(tmp_path):
    tel = synthetic(seconds=60)
    path = tmp_path / "range.mcap"
    write(path, tel, chunk_size=20_000)  # many chunks
    rec = Recording(path)
    assert len(rec.chunks) > 3
    part = rec.read(12.5, 31.0)
    t = tel.frames.t_ns
    sel = (t >= 12_500_000_000) & (t < 31_000_000_000)
    assert_series_equal(tel.frames.take(sel), part.frames)
    assert [e.t_s for e in part.events] == [e.t_s for e in tel.events if 12.5 <= e.t_s < 31.0]
    # Span by span, in time order, the spans add up to the whole.
    spans = list(rec.spans())
    assert len(spans) > 1
    assert_series_equal(tel.frames, Telemetry.concat(spans, NAMES).frames)


def test_records_are_merged_in_time_order():
    tel = synthetic(seconds=5)
    recs = list(tel.records())
    times = [r.t_ns for r in recs]
    assert times == sorted(times)
    assert sum(isinstance(r, FrameView) for r in recs) == len(tel.frames)
    assert sum(isinstance(r, HousekeepingView) for r in recs) == len(tel.housekeeping)
    assert sum(isinstance(r, Event) for r in recs) == len(tel.events)


def test_truncated_recording_recovers_every_complete_chunk(tmp_path, pass_recording):
    full = Recording(pass_recording).read()
    data = pass_recording.read_bytes()
    for fraction in (0.3, 0.77):
        cut = tmp_path / f"cut{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        with pytest.warns(RecoveryWarning, match=r"truncated recording .* recovered \d+ complete chunks"):
            rec = Recording(cut)
        assert not rec.complete
        part = rec.read()
        assert 0 < len(part.frames) < len(full.frames)
        # What is recovered is exactly the beginning of the pass, without holes.
        assert_series_equal(full.frames.take(slice(0, len(part.frames))), part.frames)
        assert rec.body().accel_names == NAMES  # metadata written at the start survives
        note = rec.recovery_note()
        assert "data up to t = " in note


def test_killed_writer_loses_at_most_the_chunk_in_progress(tmp_path):
    """A writer that never closes (killed process): flushed data is all readable."""
    tel = synthetic(seconds=30)
    path = tmp_path / "killed.mcap"
    w = RecordingWriter(path, flush_interval_s=0.0)  # flush at every write, as in real time
    f = tel.frames
    for s in range(0, 30, 5):
        w.write_span({"/mss/frames": f.between(s * 10**9, (s + 5) * 10**9)})
    # No close(): copy the file as the crash left it.
    snapshot = tmp_path / "snapshot.mcap"
    shutil.copy(path, snapshot)
    with pytest.warns(RecoveryWarning):
        rec = Recording(snapshot)
    assert_series_equal(f, rec.read().frames)
    w.close()


def test_malformed_packet_is_skipped_and_named(tmp_path):
    tel = synthetic(seconds=6)
    path = tmp_path / "bad.mcap"
    with RecordingWriter(path) as w:
        msgs = w.packets("/mss/frames", tel.frames)
        bad_time = msgs[2][0]
        msgs[2] = (bad_time, msgs[2][1], b"\xff\xff\xff garbage")
        w.write_messages(msgs)
    with pytest.warns(RecoveryWarning, match=rf"/mss/frames: skipped a malformed packet at log_time {bad_time} ns"):
        back = Recording(path).read()
    keep = (tel.frames.t_ns < bad_time) | (tel.frames.t_ns >= bad_time + 10**9)
    assert_series_equal(tel.frames.take(keep), back.frames)


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not mcap")
    with pytest.raises(RecordingError, match="x.mcap: not an MCAP file"):
        Recording(p)
    with pytest.raises(RecordingError, match="file not found"):
        Recording(tmp_path / "missing.mcap")


def test_official_mcap_reader_decodes_the_recording(steady_recording):
    """What Foxglove and the mcap tools see: embedded protobuf schemas, one channel per topic."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(steady_recording, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert {"/mss/frames", "/mss/housekeeping", "/mss/events", "/truth/kinematics", "/truth/state"} <= set(topics)
        assert all(c.message_encoding == "protobuf" for c in topics.values())
        assert summary.schemas[topics["/mss/frames"].schema_id].name == "streamest.v1.MssFrames"
        n = 0
        for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=["/mss/frames"]):
            assert message.log_time == decoded.t_ns[0]  # log_time = first sample time, ns
            assert len(decoded.accel_counts) == 6 * len(decoded.t_ns)
            n += len(decoded.t_ns)
    assert n == len(Recording(steady_recording).read().frames)
