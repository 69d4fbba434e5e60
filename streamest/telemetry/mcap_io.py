"""Reading and writing recordings: MCAP, protobuf-encoded, schemas embedded, one topic per stream.

Writing uses the official `mcap` writer. Reading scans the file's records itself (the MCAP format
is a flat sequence of opcode/length records) and decodes a chunk's packets of one topic in one
protobuf parse, which is what makes a 26 h pass read in seconds; schema, channel and metadata
records are parsed with the `mcap` library's record classes. The scan needs no footer: a
truncated recording (a crash mid-pass) gives every complete chunk, with a warning that says how
much was recovered.
"""

from __future__ import annotations

import io
import json
import os
import struct
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata, Schema
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from ..version import __version__
from ..config.body import body_from_dict
from ..outputs import claim, partial_path, release, track_partial, untrack_partial
from .frames import Event, Series, Telemetry
from .schema import MESSAGES, NUMPY_DTYPES, TELEMETRY_TOPICS, TOPICS, TRUTH_PREFIX, descriptor_set_bytes, message_class

MAGIC = b"\x89MCAP0\r\n"
AUX_TOPIC = "/aux/channels"
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
MAX_CHUNK_BYTES = 1 << 31  # a chunk claiming more is damaged (streamest writes 1 MiB chunks)


class RecordingError(ValueError):
    """A recording cannot be read, or a packet in it is malformed (the message names which)."""


class RecoveryWarning(UserWarning):
    """A truncated or damaged recording was read up to its last complete chunk."""


# --------------------------------------------------------------------------------------------
# encoding
# --------------------------------------------------------------------------------------------
def encode_packet(kind: str, series: Series, start: int = 0, stop: int | None = None) -> bytes:
    """Serialize rows [start, stop) of a series as one packet message."""
    m = MESSAGES[kind]
    cls = message_class(kind)
    kw = {}
    for f in m.fields:
        if f.width == "names":
            kw[f.name] = list(series.accel_names)
        else:
            kw[f.name] = series.columns[f.name][start:stop].ravel().tolist()
    return cls(**kw).SerializeToString()


def encode_event(ev: Event) -> bytes:
    """Serialize an Event."""
    return message_class("Event")(t_ns=ev.t_ns, kind=ev.kind, name=ev.name, duration_s=ev.duration_s,
                                  value=ev.value, text=ev.text).SerializeToString()


def decode_packets(kind: str, datas: list[bytes], topic: str = "", log_times: list[int] | None = None) -> Series:
    """Decode packets of one message type into one Series.

    All packets are parsed at once (protobuf concatenation merges repeated fields); if that
    fails or the columns do not fit together, packets are decoded one by one and each bad one is
    skipped with a RecoveryWarning naming its topic and log time, so no good packet is lost.
    """
    if not datas:
        raise ValueError("no packets")
    try:
        return _decode_merged(kind, b"".join(datas), datas[0])
    except RecordingError:
        if len(datas) == 1:
            raise
    good = []
    for i, d in enumerate(datas):
        try:
            good.append(_decode_merged(kind, d, d))
        except RecordingError as exc:
            when = f" at log_time {log_times[i]} ns" if log_times else ""
            warnings.warn(f"{topic or kind}: skipped a malformed packet{when}: {exc}", RecoveryWarning,
                          stacklevel=3)
    if not good:
        raise RecordingError(f"{topic or kind}: no packet could be decoded")
    return Series.concat(good)


def _decode_merged(kind: str, blob: bytes, first: bytes) -> Series:
    cls = message_class(kind)
    m = MESSAGES[kind]
    try:
        msg = cls.FromString(blob)
        names_field = next((f.name for f in m.fields if f.width == "names"), None)
        names = tuple(getattr(cls.FromString(first), names_field)) if names_field else ()
    except Exception as exc:  # protobuf raises DecodeError or a RuntimeWarning-like error
        raise RecordingError(f"not a valid {kind} packet ({exc})") from None
    n = len(msg.t_ns)
    cols: dict[str, np.ndarray] = {}
    for f in m.columns:
        width = len(names) if f.width == "M" else int(f.width)
        arr = np.array(getattr(msg, f.name), dtype=NUMPY_DTYPES[f.proto_type])
        if arr.size == 0 and n and f.optional:  # a field added later: an older packet does not have it
            arr = np.full(n * width, np.nan, dtype=NUMPY_DTYPES[f.proto_type])
        if arr.size != n * width:
            raise RecordingError(f"{kind}.{f.name} has {arr.size} values for {n} samples x {width}")
        cols[f.name] = arr if f.width == 1 else arr.reshape(n, width)  # M-wide stays 2-D for one name
    return Series(kind, cols, names)


def decode_event(data: bytes) -> Event:
    """Decode one Event message."""
    try:
        m = message_class("Event").FromString(data)
    except Exception as exc:
        raise RecordingError(f"not a valid Event ({exc})") from None
    return Event(int(m.t_ns), m.kind, m.name, float(m.duration_s), float(m.value), m.text)


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------
class RecordingWriter:
    """Writes a recording; flushes a chunk at least every `flush_interval_s` of wall time.

    A killed process loses at most the chunk in progress, so at most about flush_interval_s
    of data when writing in real time; the rest stays readable (see Recording). With
    `atomic` the file is written beside `path` (NAME.partial-PID.mcap) and moved into place when it
    is closed complete; leaving the `with` block by an exception removes it, so whatever was at
    `path` before stays as it was.
    """

    def __init__(self, path: str | Path, *, chunk_size: int = 1 << 20, flush_interval_s: float = 1.0,
                 packet_s: float = 1.0, compress: bool = True, atomic: bool = False) -> None:
        self.path = Path(path)
        claim(self.path)  # a second writer of the same target is refused (the API has claimed it already)
        self.writing_path = partial_path(self.path) if atomic else self.path
        if atomic:
            track_partial(self.writing_path)
        try:
            self._fh = open(self.writing_path, "wb")
        except BaseException:
            release(self.path)
            raise
        self._w = McapWriter(self._fh, chunk_size=chunk_size,
                             compression=CompressionType.ZSTD if compress else CompressionType.NONE)
        self._w.start(profile="", library=f"streamest {__version__}")
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.packet_ns = int(round(packet_s * 1e9))
        self.messages = 0
        self._closed = False

    def _channel(self, topic: str, kind: str) -> int:
        if topic not in self._channels:
            if kind not in self._schema_ids:
                self._schema_ids[kind] = self._w.register_schema(
                    f"streamest.v1.{kind}", "protobuf", descriptor_set_bytes())
            self._channels[topic] = self._w.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=self._schema_ids[kind],
                metadata={"streamest.kind": kind})
        return self._channels[topic]

    def add_metadata(self, name: str, data: dict) -> None:
        """Add a metadata record; non-string values are stored as one JSON string under 'json'."""
        if not all(isinstance(v, str) for v in data.values()):
            data = {"json": json.dumps(data)}
        self._w.add_metadata(name, data)
        self._fh.flush()

    def packets(self, topic: str, series: Series, packet_ns: int | None = None) -> list[tuple[int, int, bytes]]:
        """Encode a series into packets grouped by whole packet periods: (log_time, channel, data)."""
        if not len(series):
            return []
        ch = self._channel(topic, series.kind)
        t = series.t_ns
        group = t // (packet_ns or self.packet_ns)
        cuts = np.flatnonzero(np.diff(group)) + 1
        starts = np.concatenate([[0], cuts])
        stops = np.concatenate([cuts, [len(t)]])
        return [(int(t[a]), ch, encode_packet(series.kind, series, int(a), int(b)))
                for a, b in zip(starts, stops)]

    def event_message(self, topic: str, ev: Event) -> tuple[int, int, bytes]:
        """Encode an event: (log_time, channel, data)."""
        return (ev.t_ns, self._channel(topic, "Event"), encode_event(ev))

    def write_messages(self, messages: Iterable[tuple[int, int, bytes]]) -> None:
        """Write encoded messages in log-time order (stable, so ties keep the given order)."""
        for log_time, ch, data in sorted(messages, key=lambda m: m[0]):
            self._w.add_message(ch, log_time, data, log_time)
            self.messages += 1
        if time.monotonic() - self._last_flush >= self._flush_interval_s:
            self.flush()

    def write_span(self, series_by_topic: dict[str, Series], events: list[Event] = (),
                   packet_ns: dict[str, int] | None = None) -> None:
        """Write a span of several streams, interleaved in time order."""
        msgs = [m for topic, s in series_by_topic.items()
                for m in self.packets(topic, s, (packet_ns or {}).get(topic))]
        msgs += [self.event_message("/mss/events", e) for e in events]
        self.write_messages(msgs)

    def flush(self) -> None:
        """Finish the chunk in progress and push it to the OS."""
        self._w.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary and footer, close the file and (atomic) move it into place."""
        if not self._closed:
            self._w.finish()
            self._fh.close()
            self._closed = True
            if self.writing_path != self.path:
                os.replace(self.writing_path, self.path)
                untrack_partial(self.writing_path)
            release(self.path)

    def abandon(self) -> None:
        """Close without finishing; an atomic writer's file is removed (the target is untouched)."""
        if not self._closed:
            self._fh.close()
            self._closed = True
            if self.writing_path != self.path:
                self.writing_path.unlink(missing_ok=True)
                untrack_partial(self.writing_path)
            release(self.path)

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, exc_type, *_exc) -> None:
        if exc_type is not None and self.writing_path != self.path:
            self.abandon()
        else:
            self.close()


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
@dataclass
class ChunkInfo:
    """Where a chunk's records are, and the time range of its messages."""

    records_offset: int
    records_length: int
    start_ns: int
    end_ns: int
    compression: str
    uncompressed_size: int
    cut: bool = False  # the file ends inside this chunk: only its records up to the cut are read


@dataclass
class _Scan:
    header_library: str = ""
    chunks: list[ChunkInfo] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    complete: bool = False
    problem: str = ""
    good_bytes: int = 0
    file_bytes: int = 0


class _Malformed(Exception):
    """A schema, channel, metadata or header record that does not parse."""


def _parse(cls, body: bytes):
    try:
        return cls.read(ReadDataStream(io.BytesIO(body)))
    except Exception as exc:  # the mcap library raises EndOfFile, UnicodeDecodeError, struct.error, ...
        raise _Malformed(f"a malformed {cls.__name__.lower()} record ({type(exc).__name__})") from None


class Recording:
    """A recording on disk, read without loading it whole.

    `read()` gives columnar telemetry for a time range, `spans()` yields it span by span,
    `read_truth()` gives the simulation truth (scoring only; estimators never call it).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"{self.path}: file not found")
        self._scan = self._scan_file()
        if not self._scan.complete:
            warnings.warn(self.recovery_note(), RecoveryWarning, stacklevel=2)

    # -- the scan --------------------------------------------------------------------------
    def _scan_file(self) -> _Scan:
        s = _Scan(file_bytes=self.path.stat().st_size)
        with open(self.path, "rb") as fh:
            if fh.read(8) != MAGIC:
                raise RecordingError(f"{self.path}: not an MCAP file (bad magic)")
            pos = 8
            s.good_bytes = 8
            while True:
                head = fh.read(9)
                if len(head) < 9:
                    s.problem = "the file ends without a footer" if not head else "the last record is cut"
                    break
                op, length = _REC.unpack(head)
                if pos + 9 + length > s.file_bytes:
                    s.problem = f"a record (opcode 0x{op:02x}) at byte {pos} is cut off"
                    if op == Opcode.CHUNK:  # a writer killed mid-chunk: its records up to the cut are data
                        cut = self._cut_chunk(fh, pos, s.file_bytes)
                        if cut is not None:
                            s.chunks.append(cut)
                    break
                if op == Opcode.CHUNK:
                    c = self._chunk_header(fh, pos, pos + 9 + length)
                    if c is None or c.records_offset + c.records_length > pos + 9 + length:
                        raise RecordingError(f"{self.path}: the chunk at byte {pos} has a malformed header")
                    s.chunks.append(c)
                    fh.seek(pos + 9 + length)
                elif op in (Opcode.METADATA, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.HEADER):
                    body = fh.read(length)
                    try:
                        self._scan_record(s, op, body)
                    except (_Malformed, struct.error) as exc:
                        warnings.warn(f"{self.path}: skipped {exc if isinstance(exc, _Malformed) else 'a malformed header'}"
                                      f" at byte {pos}", RecoveryWarning, stacklevel=3)
                elif op == Opcode.FOOTER:
                    s.complete = True
                    s.good_bytes = pos + 9 + length
                    break
                else:
                    fh.seek(pos + 9 + length)
                pos += 9 + length
                s.good_bytes = pos
        return s

    @staticmethod
    def _scan_record(s: _Scan, op: int, body: bytes) -> None:
        if op == Opcode.METADATA:
            md = _parse(Metadata, body)
            s.metadata[md.name] = md.metadata
        elif op == Opcode.SCHEMA:
            sc = _parse(Schema, body)
            s.schemas[sc.id] = sc
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, body)
            s.channels[c.id] = c
        else:
            (n,) = struct.unpack_from("<I", body, 0)
            (m,) = struct.unpack_from("<I", body, 4 + n)
            s.header_library = body[8 + n:8 + n + m].decode(errors="replace")

    def _chunk_header(self, fh, pos: int, limit: int) -> ChunkInfo | None:
        """The chunk record at `pos` (the file read up to `limit`); None if its header does not fit."""
        fh.seek(pos + 9)
        hdr = fh.read(_CHUNK_HEAD.size + 4)
        if len(hdr) < _CHUNK_HEAD.size + 4 or pos + 9 + len(hdr) > limit:
            return None
        start, end, usize, _crc = _CHUNK_HEAD.unpack(hdr[:_CHUNK_HEAD.size])
        (clen,) = struct.unpack("<I", hdr[_CHUNK_HEAD.size:])
        rec_off = pos + 9 + _CHUNK_HEAD.size + 4 + clen + 8
        if rec_off > limit:
            return None
        comp = fh.read(clen).decode("ascii", errors="replace")
        (rlen,) = struct.unpack("<Q", fh.read(8))
        return ChunkInfo(rec_off, rlen, start, end, comp, usize)

    def _cut_chunk(self, fh, pos: int, file_bytes: int) -> ChunkInfo | None:
        """A chunk the file ends inside: its records up to the end of the file."""
        c = self._chunk_header(fh, pos, file_bytes)
        if c is None or c.records_offset >= file_bytes:
            return None
        c.records_length = file_bytes - c.records_offset
        c.cut = True
        return c

    def recovery_note(self) -> str:
        """What a truncated recording gave back."""
        s = self._scan
        if s.complete:
            return f"{self.path}: complete"
        whole = [c for c in s.chunks if not c.cut]
        end = max((c.end_ns for c in whole), default=0) * 1e-9
        part = " and the readable start of the chunk it cuts" if len(whole) < len(s.chunks) else ""
        return (f"{self.path}: truncated recording ({s.problem}); recovered {len(whole)} complete "
                f"chunks{part}, {s.good_bytes} of {s.file_bytes} bytes, complete data up to t = {end:.1f} s")

    @property
    def complete(self) -> bool:
        """False for a recording that was cut off (read up to its last complete chunk)."""
        return self._scan.complete

    @property
    def chunks(self) -> list[ChunkInfo]:
        """The chunks found, in file order."""
        return self._scan.chunks

    # -- metadata ------------------------------------------------------------------------------
    def metadata(self, name: str) -> dict | None:
        """A metadata record; a record with one 'json' key is returned decoded."""
        md = self._scan.metadata.get(name)
        if md is None:
            return None
        if set(md) == {"json"}:
            try:
                return json.loads(md["json"])
            except json.JSONDecodeError as exc:
                raise RecordingError(f"{self.path}: metadata {name!r} is not valid JSON: {exc}") from None
        return dict(md)

    @property
    def metadata_names(self) -> list[str]:
        """Names of the metadata records."""
        return list(self._scan.metadata)

    def free_flight_s(self) -> tuple[float, float] | None:
        """The free-flight window of an imported log (metadata streamest.import), s; None without one.

        The end is nudged past the last frame's time so that [start, end) holds it."""
        ff = (self.metadata("streamest.import") or {}).get("free_flight")
        return (float(ff["start_s"]), float(ff["end_s"]) + 1e-6) if ff else None

    def free_flight_end_reason(self) -> str | None:
        """How the imported log's free flight ends ("end of log", "residual above threshold"); None without one."""
        ff = (self.metadata("streamest.import") or {}).get("free_flight")
        return ff.get("end_reason") if ff else None

    def body(self):
        """The body description the recording carries (metadata streamest.body)."""
        data = self.metadata("streamest.body")
        if data is None:
            raise RecordingError(f"{self.path}: no streamest.body metadata; pass the body file explicitly")
        return body_from_dict(data, source=f"{self.path} metadata streamest.body")

    # -- messages ------------------------------------------------------------------------------
    def _chunk_records(self, fh, c: ChunkInfo) -> bytes:
        fh.seek(c.records_offset)
        raw = fh.read(c.records_length)
        if c.compression == "zstd":
            if c.cut:  # a stream decoder gives back every block before the cut
                return zstandard.ZstdDecompressor().decompressobj().decompress(raw)
            if not 0 <= c.uncompressed_size <= MAX_CHUNK_BYTES:
                raise RecordingError(f"the chunk claims {c.uncompressed_size} bytes uncompressed")
            return zstandard.ZstdDecompressor().decompress(raw, max_output_size=c.uncompressed_size)
        if c.compression == "lz4":
            import lz4.frame  # only for recordings written by other tools

            return lz4.frame.decompressobj().decompress(raw) if c.cut else lz4.frame.decompress(raw)
        if c.compression == "":
            return raw
        raise RecordingError(f"{self.path}: unsupported chunk compression {c.compression!r}")

    def _topic_of(self, channel_id: int) -> str:
        ch = self._scan.channels.get(channel_id)
        return ch.topic if ch else ""

    def iter_raw(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None, chunk_indices: Iterable[int] | None = None
                 ) -> Iterator[tuple[ChunkInfo, list[tuple[str, int, bytes]]]]:
        """Per chunk (all, or those of chunk_indices), the selected messages as (topic, log_time, data), in file order."""
        wanted = set(topics) if topics is not None else None
        chunks = self._scan.chunks if chunk_indices is None else [self._scan.chunks[i] for i in chunk_indices]
        with open(self.path, "rb") as fh:
            for c in chunks:
                if (start_ns is not None and c.end_ns < start_ns) or (end_ns is not None and c.start_ns >= end_ns):
                    continue
                try:
                    buf = self._chunk_records(fh, c)
                except (zstandard.ZstdError, RecordingError, OverflowError, MemoryError, RuntimeError) as exc:
                    warnings.warn(f"{self.path}: skipped a damaged chunk at byte {c.records_offset}: {exc}",
                                  RecoveryWarning, stacklevel=2)
                    continue
                out = []
                pos, n = 0, len(buf)
                mv = memoryview(buf)
                while pos + 9 <= n:
                    op, length = _REC.unpack_from(buf, pos)
                    body = pos + 9
                    if body + length > n:  # a record cut off (a cut chunk) or a length that lies
                        if not c.cut:
                            warnings.warn(f"{self.path}: the chunk at byte {c.records_offset} ends inside a "
                                          "record; kept the records before it", RecoveryWarning, stacklevel=2)
                        break
                    if op == Opcode.MESSAGE:
                        if length < _MSG.size:
                            warnings.warn(f"{self.path}: skipped a malformed message record in the chunk at byte "
                                          f"{c.records_offset}", RecoveryWarning, stacklevel=2)
                            pos = body + length
                            continue
                        ch, _seq, log_time, _pub = _MSG.unpack_from(buf, body)
                        topic = self._topic_of(ch)
                        if (wanted is None or topic in wanted) and \
                                (start_ns is None or log_time >= start_ns) and (end_ns is None or log_time < end_ns):
                            out.append((topic, log_time, mv[body + 22:body + length]))
                    elif op in (Opcode.CHANNEL, Opcode.SCHEMA):
                        try:
                            self._scan_record(self._scan, op, bytes(mv[body:body + length]))
                        except _Malformed as exc:
                            warnings.warn(f"{self.path}: skipped {exc} in the chunk at byte {c.records_offset}",
                                          RecoveryWarning, stacklevel=2)
                    pos = body + length
                yield c, out

    def kind_of(self, topic: str) -> str:
        """The message type of a topic's channel ("" if the recording has no such topic)."""
        for ch in self._scan.channels.values():
            if ch.topic == topic:
                kind = ch.metadata.get("streamest.kind")
                if kind:
                    return kind
                sc = self._scan.schemas.get(ch.schema_id)
                if sc is not None:
                    return sc.name.rsplit(".", 1)[-1]
        return TOPICS.get(topic, "")

    def decode_chunk(self, msgs: list[tuple[str, int, bytes]]) -> tuple[dict[str, Series], list[Event]]:
        """A chunk's raw messages (topic, log time, bytes) as columnar series per topic, and its events."""
        by_topic: dict[str, tuple[list, list]] = {}
        for topic, lt, data in msgs:
            d, t = by_topic.setdefault(topic, ([], []))
            d.append(bytes(data))
            t.append(lt)
        series, events = {}, []
        for topic, (datas, lts) in by_topic.items():
            kind = self.kind_of(topic)
            if kind == "Event":
                for d, lt in zip(datas, lts):
                    try:
                        events.append(decode_event(d))
                    except RecordingError as exc:
                        warnings.warn(f"{topic}: skipped a malformed event at log_time {lt} ns: {exc}",
                                      RecoveryWarning, stacklevel=3)
            elif kind in MESSAGES:
                try:
                    series[topic] = decode_packets(kind, datas, topic, lts)
                except RecordingError as exc:
                    warnings.warn(f"{self.path}: {exc}", RecoveryWarning, stacklevel=3)
        return series, events

    def read_series(self, topics: Iterable[str], start_ns: int | None = None,
                    end_ns: int | None = None) -> tuple[dict[str, Series], list[Event]]:
        """Columnar samples of the given topics in [start_ns, end_ns), and events."""
        topics = list(topics)
        parts: dict[str, list[Series]] = {t: [] for t in topics}
        events: list[Event] = []
        for _c, msgs in self.iter_raw(topics, None if start_ns is None else start_ns - 10**10, end_ns):
            ser, ev = self.decode_chunk(msgs)
            for t, s in ser.items():
                parts[t].append(s)
            events += ev
        out = {}
        for t, p in parts.items():
            kind = self.kind_of(t)
            if kind not in MESSAGES:
                kind = TOPICS.get(t, "")
            if kind in MESSAGES and kind != "Event":
                p = [x for x in p if x.kind == kind]
                names = p[0].accel_names if p else ()
                same = [x for x in p if x.accel_names == names]
                if len(same) < len(p):
                    warnings.warn(f"{self.path}: {t}: skipped {len(p) - len(same)} chunk(s) whose accelerometer "
                                  f"names differ from {', '.join(names)}", RecoveryWarning, stacklevel=2)
                out[t] = _sorted(Series.concat(same, kind, names)).between(start_ns, end_ns)
        events = [e for e in sorted(events, key=lambda e: e.t_ns)
                  if (start_ns is None or e.t_ns >= start_ns) and (end_ns is None or e.t_ns < end_ns)]
        return out, events

    def read(self, start_s: float | None = None, end_s: float | None = None) -> Telemetry:
        """The MSS frames, housekeeping and events in [start_s, end_s) (no truth)."""
        start_ns = None if start_s is None else int(round(start_s * 1e9))
        end_ns = None if end_s is None else int(round(end_s * 1e9))
        aux = (AUX_TOPIC,) if AUX_TOPIC in self.topics else ()
        ser, ev = self.read_series(TELEMETRY_TOPICS[:2] + ("/mss/events",) + aux, start_ns, end_ns)
        names = ser["/mss/frames"].accel_names or ser["/mss/housekeeping"].accel_names
        return Telemetry(_fill_names(ser["/mss/frames"], names), _fill_names(ser["/mss/housekeeping"], names), ev,
                         ser.get(AUX_TOPIC))

    def spans(self, start_s: float | None = None, end_s: float | None = None) -> Iterator[Telemetry]:
        """Telemetry chunk by chunk in time order, never holding more than a chunk's worth."""
        for _i, span in self.chunk_spans(start_s, end_s):
            yield span

    def chunk_spans(self, start_s: float | None = None, end_s: float | None = None,
                    chunk_indices: Iterable[int] | None = None) -> Iterator[tuple[int, Telemetry]]:
        """(position in .chunks, telemetry) chunk by chunk; chunk_indices reads just those again
        (a smoother's second pass over one segment)."""
        start_ns = None if start_s is None else int(round(start_s * 1e9))
        end_ns = None if end_s is None else int(round(end_s * 1e9))
        where = {id(c): i for i, c in enumerate(self._scan.chunks)}
        for c, msgs in self.iter_raw(TELEMETRY_TOPICS + (AUX_TOPIC,), start_ns, end_ns, chunk_indices):
            ser, ev = self.decode_chunk(msgs)
            f = ser.get("/mss/frames")
            h = ser.get("/mss/housekeeping")
            x = ser.get(AUX_TOPIC)
            names = (f or h).accel_names if (f or h) is not None else ()
            span = Telemetry(_sorted(f) if f is not None else Series.empty("MssFrames", names),
                             _sorted(h) if h is not None else Series.empty("Housekeeping", names),
                             sorted(ev, key=lambda e: e.t_ns), _sorted(x) if x is not None else None)
            yield where[id(c)], span.between(start_ns, end_ns)

    def read_truth(self, start_s: float | None = None, end_s: float | None = None) -> dict[str, Series]:
        """Simulation truth topics (scoring and reports only), empty for a real recording."""
        topics = [t for t in self.topics if t.startswith(TRUTH_PREFIX)]
        if not topics:
            return {}
        start_ns = None if start_s is None else int(round(start_s * 1e9))
        end_ns = None if end_s is None else int(round(end_s * 1e9))
        ser, _ = self.read_series(topics, start_ns, end_ns)
        return ser

    @property
    def topics(self) -> list[str]:
        """Topics of the recording's channels."""
        if not self._scan.channels and self._scan.chunks:
            for _ in self.iter_raw(topics=()):
                pass  # channels of a truncated file live inside its chunks
        return sorted({c.topic for c in self._scan.channels.values()})

    @property
    def has_truth(self) -> bool:
        """Whether the recording carries simulation truth."""
        return any(t.startswith(TRUTH_PREFIX) for t in self.topics)


def _sorted(s: Series) -> Series:
    t = s.t_ns
    if len(t) > 1 and np.any(np.diff(t) < 0):
        return s.take(np.argsort(t, kind="stable"))
    return s


def _fill_names(s: Series, names: tuple[str, ...]) -> Series:
    if not len(s) and not s.accel_names and names:
        return Series.empty(s.kind, names)
    return s


def open_recording(path: str | Path) -> Recording:
    """Open a recording for reading (truncated files are recovered with a warning)."""
    return Recording(path)
