"""Play a recording over a link like a downlink: paced by sample time, optionally impaired.

Impairments (`loss=0.05,dup=0.01,reorder=0.02,delay=0.1,corrupt=0.01,truncate=0.01,unsigned=0.02,
forged=0.02`): a fraction of packets lost, sent twice, held back behind 1-5 later packets, with
one byte flipped, cut short, sent unsigned, or signed with a wrong key; with delay=S, half of
the packets are held back by up to S s of sample time. They are drawn from a seeded generator, so a test's link is repeatable.
Truth topics are never sent: the downlink carries telemetry only.
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..mcap_io import Recording
from . import codec
from ..frames import FrameView
from .link import Link, check_link, parser

IMPAIRMENTS = ("loss", "dup", "reorder", "delay", "corrupt", "truncate", "unsigned", "forged")


@dataclass
class Impairments:
    """Fractions of packets impaired (delay: the largest extra delay, s of sample time)."""

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    delay: float = 0.0
    corrupt: float = 0.0
    truncate: float = 0.0
    unsigned: float = 0.0
    forged: float = 0.0

    @classmethod
    def parse(cls, spec: str | dict | None) -> "Impairments":
        """From 'loss=0.05,dup=0.01' (or a dict); unknown names and values outside [0, 1] are refused."""
        if spec is None or spec == "":
            return cls()
        items = spec.items() if isinstance(spec, dict) else (
            kv.split("=", 1) if "=" in kv else (kv, "") for kv in spec.split(",") if kv.strip())
        out = cls()
        for k, v in items:
            k = k.strip()
            if k not in IMPAIRMENTS:
                raise ValueError(f"--impair: unknown impairment {k!r} (known: {', '.join(IMPAIRMENTS)})")
            try:
                x = float(v)
            except ValueError:
                raise ValueError(f"--impair: {k}={v!r} is not a number") from None
            if x < 0 or (k != "delay" and x > 1):
                raise ValueError(f"--impair: {k}={x} must be in [0, 1]" + (" (a fraction of packets)" if k != "delay" else ""))
            setattr(out, k, x)
        return out


@dataclass
class PlayStats:
    """What the player sent."""

    packets: int = 0
    frames: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    truncated: int = 0
    unsigned: int = 0
    forged: int = 0
    lost_frame_counters: list = field(default_factory=list)
    wall_s: float = 0.0
    keepalive_heartbeats: int = 0  # heartbeats sent while the player was stalled (no packet for 0.5 s of wall time)

    def to_dict(self) -> dict:
        """JSON-ready counts."""
        d = {k: v for k, v in self.__dict__.items() if k != "lost_frame_counters"}
        d["lost_frames"] = len(self.lost_frame_counters)
        return d


def play(recording: str | Path, link: str, *, speed: float = 1.0, impair: str | dict | Impairments | None = None,
         signing_key: bytes | None = None, seed: int = 0, start_s: float | None = None, end_s: float | None = None,
         progress: Callable[[float], None] | None = None, stop: Callable[[], bool] | None = None) -> PlayStats:
    """Send a recording's telemetry over `link` at `speed` x real time; returns what was sent and impaired."""
    if not speed > 0:
        raise ValueError(f"play: speed must be > 0, got {speed}")
    for name, v in (("start", start_s), ("end", end_s)):
        if v is not None and not math.isfinite(v):
            raise ValueError(f"--{name} {v}: not a finite time")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise ValueError(f"--start {start_s:g} s is not before --end {end_s:g} s: nothing to send")
    check_link(link, sending=True)
    imp = impair if isinstance(impair, Impairments) else Impairments.parse(impair)
    if (imp.unsigned or imp.forged) and signing_key is None:
        raise ValueError("play: the unsigned and forged impairments need a signing key")
    rec = Recording(recording)
    body = rec.body()
    body_dict = body.to_dict()
    out = KeepAlive(Link(link), signing_key)
    mav = parser(key=signing_key, sign_outgoing=signing_key is not None)
    plain = parser() if signing_key is not None else None
    wrong = parser(key=bytes(31) + b"\x01", sign_outgoing=True) if signing_key is not None else None
    rng = np.random.default_rng(seed)
    st = PlayStats()
    held: list = []  # (release after n more packets, order, data)
    late: list = []  # heap of (due sample time ns, order, data)
    order = 0
    t0_wall = time.perf_counter()
    t0_ns: int | None = None
    next_source_ns: int | None = None
    end_ns = max((c.end_ns for c in rec.chunks), default=1)
    start_ns = min((c.start_ns for c in rec.chunks), default=0)
    if start_s is not None and start_s * 1e9 > end_ns:
        raise ValueError(f"--start {start_s:g} s is after the recording's end ({end_ns * 1e-9:.1f} s)")
    if end_s is not None and end_s * 1e9 < start_ns:
        raise ValueError(f"--end {end_s:g} s is before the recording's start ({start_ns * 1e-9:.1f} s)")

    def due(t_ns: int) -> None:
        wait = t0_wall + (t_ns - t0_ns) * 1e-9 / speed - time.perf_counter()
        if wait > 0:
            time.sleep(wait)

    def send(data: bytes) -> None:
        st.packets += 1
        out.write(data)
        if imp.dup and rng.random() < imp.dup:
            st.duplicated += 1
            out.write(data)

    def flush_late(now_ns: int) -> None:
        while late and late[0][0] <= now_ns:
            send(heapq.heappop(late)[2])

    stopped = False
    for span in rec.spans(start_s, end_s):
        for k, r in enumerate(span.records()):
            if stop is not None and k % 30 == 0 and stop():
                stopped = True
                break
            t_ns = r.t_ns
            if t0_ns is None:
                t0_ns = t_ns
                next_source_ns = t_ns
            if t_ns >= next_source_ns:
                for extra in (codec.heartbeat_message(mav), codec.source_message(mav, body_dict, body.accel_names, st.frames)):
                    out.write(extra)
                next_source_ns = t_ns + 1_000_000_000
            due(t_ns)
            flush_late(t_ns)
            # packed after the once-a-second packets: a signed stream's timestamps must only increase
            data, is_frame, counter = _packet(mav, plain, wrong, r, imp, rng, st)
            if is_frame:
                st.frames += 1
            if data is None:
                st.lost += 1
                if is_frame:
                    st.lost_frame_counters.append(counter)
                continue
            order += 1
            if imp.delay and rng.random() < 0.5:
                heapq.heappush(late, (t_ns + int(rng.uniform(0, imp.delay) * 1e9), order, data))
                st.reordered += 1
                continue
            if imp.reorder and rng.random() < imp.reorder:
                held.append([int(rng.integers(1, 6)), order, data])
                st.reordered += 1
                continue
            send(data)
            for h in held:
                h[0] -= 1
            for h in [h for h in held if h[0] <= 0]:
                held.remove(h)
                send(h[2])
        if stopped:
            break
        if progress and len(span.frames):
            progress(min(1.0, (int(span.frames.t_ns[-1]) - start_ns) / max(end_ns - start_ns, 1)))
    for h in held:
        send(h[2])
    for _, _, data in sorted(late):
        send(data)
    if t0_ns is not None:  # the final count, so that the monitor can account for the last second too
        for _ in range(3):  # thrice: one of them lost must not leave the last second unaccounted
            out.write(codec.source_message(mav, body_dict, body.accel_names, st.frames))
    st.wall_s = time.perf_counter() - t0_wall
    out.close()
    st.keepalive_heartbeats = out.heartbeats
    if not st.frames and not stopped:
        raise ValueError(f"{recording}: no MSS frames between {start_s or 0:g} s and "
                         + (f"{end_s:g} s" if end_s is not None else "the end") + "; nothing was sent")
    return st


class KeepAlive:
    """The link play writes to, with a HEARTBEAT of its own (component 2, so its own signing stream)
    whenever `idle_s` of wall time pass without a packet: a player stalled by a busy machine or a slow
    read keeps the monitor's idle timer from ending a pass that is still arriving."""

    def __init__(self, link: Link, key: bytes | None = None, idle_s: float = 0.5) -> None:
        self.link, self.idle_s = link, idle_s
        self.mav = parser(src_component=2, key=key, sign_outgoing=key is not None)
        self.heartbeats = 0
        self._lock = threading.Lock()  # one writer at a time: a TCP stream must not interleave packets
        self._last = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="streamest-play-keepalive", daemon=True)
        self._thread.start()

    def write(self, data: bytes) -> None:
        """Send a packet (and note that the link is alive)."""
        with self._lock:
            self.link.write(data)
            self._last = time.monotonic()

    def _run(self) -> None:
        while not self._stop.wait(self.idle_s / 2):
            with self._lock:
                if time.monotonic() - self._last >= self.idle_s:
                    self.link.write(codec.heartbeat_message(self.mav))
                    self._last = time.monotonic()
                    self.heartbeats += 1

    def close(self) -> None:
        """Stop the heartbeats and close the link."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.link.close()


def _packet(mav, plain, wrong, r, imp: Impairments, rng, st: PlayStats) -> tuple[bytes | None, bool, int]:
    """(bytes, is_frame, counter) of one record: None bytes when it is lost, else with the byte-level
    impairments applied (so that each count is of packets that went out)."""
    is_frame = isinstance(r, FrameView)
    counter = r.counter if is_frame else -1
    if imp.loss and rng.random() < imp.loss:
        mav.seq = (mav.seq + 1) % 256  # the sequence number a lost packet took
        return None, is_frame, counter
    p = mav
    if imp.unsigned and rng.random() < imp.unsigned:
        p, st.unsigned = plain, st.unsigned + 1
    elif imp.forged and rng.random() < imp.forged:
        p, st.forged = wrong, st.forged + 1
    data = codec.encode_record(p, r)
    if p is not mav:
        mav.seq = (mav.seq + 1) % 256
    if imp.corrupt and rng.random() < imp.corrupt:
        b = bytearray(data)
        i = int(rng.integers(10, len(b)))  # past the header: the CRC (or the signature) must catch it
        b[i] ^= 0xFF
        data, st.corrupted = bytes(b), st.corrupted + 1
    elif imp.truncate and rng.random() < imp.truncate:
        data, st.truncated = data[: int(rng.integers(3, len(data) - 1))], st.truncated + 1
    return data, is_frame, counter
