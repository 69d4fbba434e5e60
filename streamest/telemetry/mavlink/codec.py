"""Telemetry records <-> MSS MAVLink messages, and the classification of what the parser rejects.

Encoding is exact: sample times are int64 ns, counts int32, float fields float32 as in the
recording, so a pass sent over a loss-free link decodes to the recording's own numbers.
Nothing here knows physics.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np

from ...channels import CHANNELS
from ..frames import Event, FrameView, HousekeepingView, Telemetry
from . import dialect

_BAD_REASONS = (("crc", "bad_crc"), ("signature", "bad_signature"), ("length", "truncated"),
                ("unpack", "truncated"), ("prefix", "bad_data"), ("incompat", "bad_data"))


def body_sha(body_dict: dict) -> str:
    """First 16 hex digits of the sha256 of a body description (canonical JSON): what MSS_SOURCE carries."""
    return hashlib.sha256(json.dumps(body_dict, sort_keys=True).encode()).hexdigest()[:16]


def _pad(values: np.ndarray, fill: float = 0) -> list:
    out = list(values.tolist())
    if len(out) > dialect.MAX_ACCELS:
        raise ValueError(f"the MSS dialect carries at most {dialect.MAX_ACCELS} accelerometers, got {len(out)}")
    return out + [fill] * (dialect.MAX_ACCELS - len(out))


def _text(s: str, n: int, what: str) -> bytes:
    b = s.encode()
    if len(b) > n:
        raise ValueError(f"{what} {s!r} is longer than the dialect's {n} bytes")
    return b


def encode_records(mav, tel: Telemetry) -> Iterator[tuple[int, bytes]]:
    """(t_ns, packet bytes) of a span's records in time order (events, housekeeping, frames at a tie)."""
    for r in tel.records():
        yield r.t_ns, encode_record(mav, r)


def encode_record(mav, r: FrameView | HousekeepingView | Event) -> bytes:
    """One record as an MSS packet (packed, signed if the packer signs)."""
    mod = dialect.module()
    if isinstance(r, FrameView):
        msg = mod.MAVLink_mss_frame_message(r.t_ns, r.counter, _pad(r.accel_counts), r.gyro_rad_s.tolist(),
                                            len(r.accel_counts))
    elif isinstance(r, HousekeepingView):
        # every channel (channels.py) under its name: the dialect's fields are named as the channels
        msg = mod.MAVLink_mss_housekeeping_message(t_ns=r.t_ns, accel_count=len(r.accel_temperature_degC), **{
            c.name: _pad(getattr(r, c.name), 0.0) if c.width == "M" else getattr(r, c.name) for c in CHANNELS})
    else:
        msg = mod.MAVLink_mss_event_message(r.t_ns, r.duration_s, r.value, _text(r.kind, 16, "event kind"),
                                            _text(r.name, 16, "event name"), _text(r.text, 64, "event text"))
    return pack(mav, msg)


def pack(mav, msg) -> bytes:
    """Pack a message with a parser's sequence number and signing (and advance the sequence)."""
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return buf


def source_message(mav, body_dict: dict, accel_names: Iterable[str], frames_sent: int) -> bytes:
    """The once-a-second MSS_SOURCE packet."""
    mod = dialect.module()
    return pack(mav, mod.MAVLink_mss_source_message(frames_sent, body_sha(body_dict).encode(),
                                                    _text(",".join(accel_names), 48, "accelerometer names")))


def heartbeat_message(mav) -> bytes:
    """A MAVLink HEARTBEAT, so that generic ground tools see the link alive."""
    mod = dialect.module()
    return pack(mav, mod.MAVLink_heartbeat_message(mod.MAV_TYPE_GENERIC, mod.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))


def _str(b) -> str:
    return (b.decode(errors="replace") if isinstance(b, (bytes, bytearray)) else str(b)).rstrip("\x00")


@dataclass
class Decoded:
    """What one batch of parsed messages held: records, and packets refused with their reason."""

    frames: list = field(default_factory=list)       # FrameView
    housekeeping: list = field(default_factory=list)  # HousekeepingView
    events: list = field(default_factory=list)       # Event
    sources: list = field(default_factory=list)      # (body_sha, accel_names, frames_sent)
    heartbeats: int = 0                               # HEARTBEATs (liveness: the sender is there)
    refused: dict = field(default_factory=dict)      # counter name -> count
    notes: list = field(default_factory=list)        # one line per refused packet kind (first few)


def classify_bad(reason: str) -> str:
    """The link counter a pymavlink BAD_DATA reason belongs to: bad_crc, bad_signature, truncated or bad_data."""
    r = reason.lower()
    for key, name in _BAD_REASONS:
        if key in r:
            return name
    return "bad_data"


def decode_messages(msgs: Iterable, n_accel: int, out: Decoded | None = None) -> Decoded:
    """Sort parsed messages into records; BAD_DATA, unknown IDs and malformed MSS packets are counted, not kept."""
    out = out or Decoded()
    for m in msgs:
        kind = m.get_type()
        if kind == "MSS_FRAME":
            if m.accel_count != n_accel:
                _refuse(out, "malformed", f"MSS_FRAME counter {m.counter}: accel_count {m.accel_count}, "
                                          f"the body has {n_accel} accelerometers")
                continue
            out.frames.append(FrameView(int(m.t_ns), int(m.counter), np.asarray(m.accel_counts[:n_accel], np.int32),
                                        np.asarray(m.gyro_rad_s, np.float32)))
        elif kind == "MSS_HOUSEKEEPING":
            if m.accel_count != n_accel:
                _refuse(out, "malformed", f"MSS_HOUSEKEEPING t_ns {m.t_ns}: accel_count {m.accel_count}, "
                                          f"the body has {n_accel} accelerometers")
                continue
            out.housekeeping.append(HousekeepingView(int(m.t_ns), **{
                c.name: np.asarray(getattr(m, c.name)[:n_accel], np.float32) if c.width == "M"
                else np.float32(getattr(m, c.name)) for c in CHANNELS}))
        elif kind == "MSS_EVENT":
            out.events.append(Event(int(m.t_ns), _str(m.kind), _str(m.name), float(m.duration_s), float(m.value),
                                    _str(m.text)))
        elif kind == "MSS_SOURCE":
            out.sources.append((_str(m.body_sha), _str(m.accel_names), int(m.frames_sent)))
        elif kind == "BAD_DATA":
            _refuse(out, classify_bad(getattr(m, "reason", "")), f"BAD_DATA: {getattr(m, 'reason', '')}")
        elif kind.startswith("UNKNOWN"):
            _refuse(out, "unknown", f"unknown message ID {getattr(m, 'get_msgId', lambda: '?')()}")
        elif kind == "HEARTBEAT":
            out.heartbeats += 1
        # other minimal.xml messages: ignored
    return out


def _refuse(out: Decoded, counter: str, note: str) -> None:
    out.refused[counter] = out.refused.get(counter, 0) + 1
    if len(out.notes) < 20:
        out.notes.append(note)
