"""The MSS MAVLink dialect, codec, link parsing and the monitor's reorder buffer (no sockets)."""

from __future__ import annotations

import numpy as np
import pytest

from streamest.telemetry.frames import Event, FrameView, HousekeepingView
from streamest.telemetry.mavlink import codec, dialect
from streamest.telemetry.mavlink.link import load_signing_key, parse, parser
from streamest.telemetry.mavlink.play import Impairments
from streamest.telemetry.mcap_io import Recording
from streamest.live.reorder import ReorderBuffer


def test_dialect_is_generated_for_mavlink2_with_private_ids(tmp_path):
    """mavgen with wire protocol 2.0 keeps the IDs above 255 (1.0 would silently drop them)."""
    py = dialect.generate(tmp_path / "mss.py")
    text = py.read_text()
    assert 'WIRE_PROTOCOL_VERSION = "2.0"' in text
    mod = dialect.module()
    for mid in (dialect.FRAME_ID, dialect.HOUSEKEEPING_ID, dialect.EVENT_ID, dialect.SOURCE_ID):
        assert mid in mod.mavlink_map and mid > 255
    assert mod.mavlink_map[dialect.FRAME_ID].msgname == "MSS_FRAME"


def _records(rec_path, n=90):
    tel = Recording(rec_path).read(end_s=n / 30)
    return tel, list(tel.records())


def test_codec_round_trip_is_exact(steady_recording):
    """Counts, float32 rates and temperatures, ns times and events come back bit for bit."""
    tel, recs = _records(steady_recording)
    tel.events.append(Event(int(1.5e9), "thruster", "Z2-Z3", duration_s=2.6333333333333333, value=0.1, text="test"))
    recs = list(tel.records())
    tx, rx = parser(), parser()
    msgs = []
    for r in recs:
        m, left = parse(rx, codec.encode_record(tx, r), datagram=True)
        assert left == 0
        msgs += m
    dec = codec.decode_messages(msgs, len(tel.accel_names))
    assert not dec.refused
    assert len(dec.frames) == len(tel.frames) and len(dec.housekeeping) == len(tel.housekeeping)
    f = tel.frames
    assert np.array_equal([x.accel_counts for x in dec.frames], f.accel_counts)
    assert np.array_equal(np.array([x.gyro_rad_s for x in dec.frames]).view(np.uint32), f.gyro_rad_s.view(np.uint32))
    assert [x.t_ns for x in dec.frames] == f.t_ns.tolist() and [x.counter for x in dec.frames] == f.counter.tolist()
    hk = tel.housekeeping
    assert np.array_equal(np.array([h.accel_temperature_degC for h in dec.housekeeping], np.float32),
                          hk.accel_temperature_degC)
    assert np.array_equal(np.array([h.bus_voltage_V for h in dec.housekeeping], np.float32), hk.bus_voltage_V)
    assert sorted(dec.events, key=lambda e: e.t_ns) == sorted(tel.events, key=lambda e: e.t_ns)


def _frame(counter: int, t_ns: int | None = None) -> FrameView:
    return FrameView(t_ns if t_ns is not None else int(round(counter / 30 * 1e9)), counter,
                     np.arange(6, dtype=np.int32) + counter, np.array([0.1, 0.2, 0.3], np.float32))


def test_bad_packets_are_counted_and_good_ones_kept():
    tx, rx = parser(), parser()
    good = [codec.encode_record(tx, _frame(k)) for k in range(4)]
    corrupt = bytearray(good[1])
    corrupt[20] ^= 0xFF
    truncated = good[2][:25]
    unknown = bytearray(good[3])
    unknown[7:10] = (44009).to_bytes(3, "little")  # an ID the dialect does not have
    out = codec.Decoded()
    lefts = 0
    for d in (good[0], bytes(corrupt), truncated, good[3], bytes(unknown), b"\x00junk"):
        m, left = parse(rx, d, datagram=True)
        lefts += left
        codec.decode_messages(m, 6, out)
    assert [f.counter for f in out.frames] == [0, 3]  # the datagram after the truncated one is intact
    assert out.refused.get("bad_crc") == 1 and out.refused.get("unknown") == 1 and out.refused.get("bad_data") == 1
    assert lefts == 1
    # a frame for another body (3 accelerometers) is refused by name, not misread
    three = FrameView(0, 0, np.arange(3, dtype=np.int32), np.zeros(3, np.float32))
    m, _ = parse(rx, codec.encode_record(tx, three), datagram=True)
    res = codec.decode_messages(m, 6)
    assert res.refused == {"malformed": 1} and "accel_count 3" in res.notes[0]


def test_signing_rejects_unsigned_and_forged():
    key = bytes(range(32))
    signer, receiver = parser(key=key, sign_outgoing=True), parser(src_system=255, key=key)
    plain, forger = parser(), parser(key=bytes(32), sign_outgoing=True)
    out = codec.Decoded()
    for p, k in ((signer, 0), (plain, 1), (forger, 2), (signer, 3)):
        m, _ = parse(receiver, codec.encode_record(p, _frame(k)), datagram=True)
        codec.decode_messages(m, 6, out)
    assert [f.counter for f in out.frames] == [0, 3]
    assert out.refused == {"bad_signature": 2}


def test_signing_key_files(tmp_path):
    (tmp_path / "hex").write_text("00" * 31 + "ff\n")
    assert load_signing_key(tmp_path / "hex") == bytes(31) + b"\xff"
    (tmp_path / "phrase").write_text("correct horse\n")
    assert len(load_signing_key(tmp_path / "phrase")) == 32
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ValueError, match="empty"):
        load_signing_key(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="missing"):
        load_signing_key(tmp_path / "missing")


def test_impairment_spec_errors_name_the_item():
    assert Impairments.parse("loss=0.05,dup=0.01").loss == 0.05
    with pytest.raises(ValueError, match="unknown impairment 'jitter'"):
        Impairments.parse("jitter=0.1")
    with pytest.raises(ValueError, match="loss=1.5"):
        Impairments.parse("loss=1.5")
    with pytest.raises(ValueError, match="not a number"):
        Impairments.parse("dup=lots")


def test_reorder_buffer_orders_drops_duplicates_counts_loss_and_gaps():
    buf = ReorderBuffer(tuple("ABCDEF"), window_s=0.2, gap_s=1.0)
    arrivals = [0, 1, 3, 2, 2, 4, 6, 7, 8, 9, 10, 11, 12] + list(range(13, 20)) + list(range(80, 90)) + [5]
    released = []
    for k in arrivals:
        buf.push([_frame(k)], [], [])
        tel = buf.release()
        if tel is not None:
            released += tel.frames.counter.tolist()
    tel = buf.release(flush=True)
    released += tel.frames.counter.tolist()
    c = buf.counts
    assert released == sorted(set(arrivals) - {5})
    assert c.duplicates == 1 and c.reordered == 1
    assert c.lost == 1 and c.late == 1  # frame 5 came after its place had been passed on
    assert c.gaps == 1 and c.gap_frames == 60 and buf.gap_log[0][2] == 60
    hk = HousekeepingView(int(0.5e9), np.zeros(6, np.float32), 20.0, 0.0, 28.0)
    buf.push([], [hk, hk], [])
    assert c.late == 3  # both copies: its frames are already filtered
