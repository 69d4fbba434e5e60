"""Order what a link delivers by sample time: duplicates dropped, late arrivals within a window
put in place, frame-counter gaps counted as loss (short) or flagged as gaps (long)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..channels import CHANNELS
from ..telemetry.frames import Event, Series, Telemetry


@dataclass
class LinkCounts:
    """The link statistics of a monitor run (the link.* keys of its summary)."""

    received: int = 0       # MSS packets accepted by the parser (frames, housekeeping, events, source)
    frames: int = 0         # distinct frames passed on to the estimator
    bad_crc: int = 0
    bad_signature: int = 0
    truncated: int = 0
    unknown: int = 0
    bad_data: int = 0       # bytes that were no packet at all
    malformed: int = 0      # MSS packets that do not fit the body (accelerometer count)
    duplicates: int = 0
    reordered: int = 0      # arrived after a later frame, put back in place
    late: int = 0           # arrived after its place was passed on: dropped (counted in lost too)
    lost: int = 0           # frames missing: short counter gaps, and every frame the sender says it sent that never came
    sender_frames: int = 0  # frames the sender says it sent (its MSS_SOURCE count), 0 if it never said
    gaps: int = 0           # counter gaps longer than the gap threshold (flagged, predicted through)
    gap_frames: int = 0     # frames inside those gaps
    link_losses: int = 0    # times the link fell silent for longer than the link-loss time
    reconnects: int = 0     # TCP peers that closed (the next connection is accepted)
    overflow: int = 0       # datagrams dropped because the receive queue was full (the estimator far behind)
    receive_buffer_bytes: int = 0  # the socket's receive buffer the OS granted (0: not a datagram link)
    bytes: int = 0

    def to_dict(self) -> dict:
        """JSON-ready counters."""
        return dict(self.__dict__)


@dataclass
class ReorderBuffer:
    """Holds records until the newest frame is `window_s` of sample time past them, then releases them in order."""

    accel_names: tuple[str, ...]
    window_s: float = 0.5
    gap_s: float = 2.0
    rate_hz: float = 30.0
    counts: LinkCounts = field(default_factory=LinkCounts)
    _frames: dict = field(default_factory=dict)   # counter -> FrameView
    _hk: dict = field(default_factory=dict)       # t_ns -> HousekeepingView
    _events: dict = field(default_factory=dict)   # (t_ns, kind, name) -> Event
    _newest_ns: int | None = None
    _released_counter: int | None = None  # the last frame counter passed on
    _released_ns: int | None = None  # the sample time up to which everything was passed on
    _released_hk: set = field(default_factory=set)
    _released_events: set = field(default_factory=set)
    _missing: set = field(default_factory=set)  # counters counted lost, in case they arrive late
    gap_log: list = field(default_factory=list)  # (t_start_s, t_end_s, missing frames) of each long gap
    frame_duplicates: int = 0  # the frames among the duplicates (the sender's count is of frames)

    def push(self, frames: list, housekeeping: list, events: list[Event]) -> None:
        """Take records just received."""
        c = self.counts
        for f in frames:
            if f.counter in self._frames:
                c.duplicates += 1
                self.frame_duplicates += 1
                continue
            if self._released_counter is not None and f.counter <= self._released_counter:
                # its place was passed on: a late one (already counted lost) or a duplicate
                if f.counter in self._missing:
                    c.late += 1
                    self._missing.discard(f.counter)
                else:
                    c.duplicates += 1
                    self.frame_duplicates += 1
                continue
            if self._newest_ns is not None and f.t_ns < self._newest_ns:
                c.reordered += 1
            self._frames[f.counter] = f
            if self._newest_ns is None or f.t_ns > self._newest_ns:
                self._newest_ns = f.t_ns
        for h in housekeeping:
            if h.t_ns in self._hk or h.t_ns in self._released_hk:
                c.duplicates += 1
            elif self._released_ns is not None and h.t_ns <= self._released_ns:
                c.late += 1  # its frames were filtered with the sample before it: dropped
            else:
                self._hk[h.t_ns] = h
        for e in events:
            key = (e.t_ns, e.kind, e.name)
            if key in self._events or key in self._released_events:
                c.duplicates += 1
            else:  # kept even when late: a firing's settling must still be honoured
                self._events[key] = e

    def pending(self) -> int:
        """Records held."""
        return len(self._frames) + len(self._hk) + len(self._events)

    def release(self, flush: bool = False) -> Telemetry | None:
        """What is older than the window (everything if flush), in time order; None when nothing is due."""
        if not self.pending():
            return None
        cut = np.inf if flush else (self._newest_ns if self._newest_ns is not None else -np.inf) - self.window_s * 1e9
        fr = sorted((f for f in self._frames.values() if f.t_ns <= cut), key=lambda f: f.counter)
        hk = sorted((h for h in self._hk.values() if h.t_ns <= cut), key=lambda h: h.t_ns)
        late_limit = self._released_ns if self._released_ns is not None else -np.inf
        ev = [e for e in self._events.values() if e.t_ns <= max(cut, late_limit)]
        if not fr and not hk and not ev:
            return None
        for f in fr:
            del self._frames[f.counter]
        for h in hk:
            del self._hk[h.t_ns]
            self._released_hk.add(h.t_ns)
        for e in ev:
            k = (e.t_ns, e.kind, e.name)
            del self._events[k]
            self._released_events.add(k)
        self._count_gaps(fr)
        if fr:
            self._released_counter = fr[-1].counter
        top = max([f.t_ns for f in fr] + [h.t_ns for h in hk], default=None)
        if top is not None:
            self._released_ns = top if self._released_ns is None else max(self._released_ns, top)
        if len(self._released_hk) > 4096:  # only recent ones can still come back as duplicates
            self._released_hk = set(sorted(self._released_hk)[-1024:])
        self.counts.frames += len(fr)
        return _telemetry(fr, hk, ev, self.accel_names)

    def _count_gaps(self, fr: list) -> None:
        c = self.counts
        prev = self._released_counter
        for f in fr:
            if prev is not None and f.counter > prev + 1:
                missing = f.counter - prev - 1
                dt_s = missing / self.rate_hz
                if dt_s <= self.gap_s:
                    c.lost += missing
                    self._missing.update(range(prev + 1, f.counter))
                else:
                    c.gaps += 1
                    c.gap_frames += missing
                    self.gap_log.append((f.t_ns * 1e-9 - dt_s, f.t_ns * 1e-9, missing))
            prev = f.counter
        if len(self._missing) > 100_000:  # a late frame older than this is counted a duplicate
            self._missing = set(sorted(self._missing)[-10_000:])


def _telemetry(frames: list, housekeeping: list, events: list, names: tuple[str, ...]) -> Telemetry:
    """Records as one span of columnar telemetry (float32 and int32 columns, as a recording gives)."""
    m = len(names)
    if frames:
        fs = Series("MssFrames", {
            "t_ns": np.array([f.t_ns for f in frames], np.int64),
            "counter": np.array([f.counter for f in frames], np.uint32),
            "accel_counts": np.array([f.accel_counts for f in frames], np.int32).reshape(len(frames), m),
            "gyro_rad_s": np.array([f.gyro_rad_s for f in frames], np.float32).reshape(len(frames), 3)}, names)
    else:
        fs = Series.empty("MssFrames", names)
    if housekeeping:
        hs = Series("Housekeeping", {
            "t_ns": np.array([h.t_ns for h in housekeeping], np.int64),
            **{c.name: np.array([getattr(h, c.name) for h in housekeeping], np.float32).reshape((-1, m) if c.width == "M"
                                                                                                else (-1,))
               for c in CHANNELS}}, names)
    else:
        hs = Series.empty("Housekeeping", names)
    return Telemetry(fs, hs, sorted(events, key=lambda e: e.t_ns))
