"""The in-memory telemetry model: columnar spans, and a per-frame view for streaming.

A `Series` holds the samples of one stream over a span as numpy columns (one row per sample,
M-wide columns in `accel_names` order). `Telemetry` bundles the MSS frames, the housekeeping and
the events of a span. Iterating `Telemetry.records()` gives the streams merged in time order,
one record at a time, as a live link would deliver them. Nothing here knows physics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, NamedTuple

import numpy as np

from ..channels import CHANNELS
from .schema import MESSAGES, NUMPY_DTYPES, MessageType


class Series:
    """Columnar samples of one message type (e.g. MssFrames) over a span."""

    def __init__(self, kind: str, columns: dict[str, np.ndarray], accel_names: tuple[str, ...] = ()) -> None:
        self.kind = kind
        self.accel_names = tuple(accel_names)
        n = len(columns["t_ns"])
        missing = [f for f in MESSAGES[kind].columns if f.optional and f.name not in columns] if kind in MESSAGES else []
        if missing:  # a column added to the schema later: nan where a producer does not give it
            columns = {**columns, **{f.name: np.full((n, len(self.accel_names)) if f.width == "M" else n, np.nan,
                                                     NUMPY_DTYPES[f.proto_type]) for f in missing}}
        self.columns = columns
        for name, col in columns.items():
            if len(col) != n:
                raise ValueError(f"{kind}.{name}: {len(col)} rows, expected {n}")

    @classmethod
    def empty(cls, kind: str, accel_names: tuple[str, ...] = ()) -> "Series":
        """A series with no samples."""
        m = MESSAGES[kind]
        cols = {}
        for f in m.columns:
            w = len(accel_names) if f.width == "M" else int(f.width)
            shape = (0,) if f.width == 1 else (0, w)  # an M-wide column stays 2-D even for one name
            cols[f.name] = np.empty(shape, dtype=NUMPY_DTYPES[f.proto_type])
        return cls(kind, cols, accel_names)

    @property
    def message_type(self) -> MessageType:
        """The schema entry of this series."""
        return MESSAGES[self.kind]

    def __len__(self) -> int:
        return len(self.columns["t_ns"])

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.__dict__["columns"][name]
        except KeyError:
            raise AttributeError(f"{self.__dict__.get('kind', 'Series')} has no column {name!r}") from None

    @property
    def t_s(self) -> np.ndarray:
        """Sample times in seconds (float64)."""
        return self.columns["t_ns"] * 1e-9

    def take(self, index) -> "Series":
        """Rows selected by a slice, boolean mask or index array."""
        return Series(self.kind, {k: v[index] for k, v in self.columns.items()}, self.accel_names)

    def between(self, start_ns: int | None = None, end_ns: int | None = None) -> "Series":
        """Samples with start_ns <= t_ns < end_ns (sorted times assumed)."""
        t = self.columns["t_ns"]
        i0 = 0 if start_ns is None else int(np.searchsorted(t, start_ns, "left"))
        i1 = len(t) if end_ns is None else int(np.searchsorted(t, end_ns, "left"))
        return self.take(slice(i0, i1))

    @classmethod
    def concat(cls, parts: list["Series"], kind: str | None = None,
               accel_names: tuple[str, ...] = ()) -> "Series":
        """Join spans of one stream in order."""
        parts = [p for p in parts if len(p)]
        if not parts:
            if kind is None:
                raise ValueError("concat of nothing needs a kind")
            return cls.empty(kind, accel_names)
        names = parts[0].accel_names
        for p in parts[1:]:
            if p.accel_names != names:
                raise ValueError(f"{p.kind}: accelerometer order changed from {names} to {p.accel_names}")
        cols = {k: np.concatenate([p.columns[k] for p in parts]) for k in parts[0].columns}
        return cls(parts[0].kind, cols, names)

    def __repr__(self) -> str:
        return f"Series({self.kind}, {len(self)} samples, columns={list(self.columns)})"


@dataclass(frozen=True)
class Event:
    """A discrete event (thruster firing, tank opening, MSS switch-on)."""

    t_ns: int
    kind: str
    name: str = ""
    duration_s: float = 0.0
    value: float = 0.0
    text: str = ""

    @property
    def t_s(self) -> float:
        """Event time, s."""
        return self.t_ns * 1e-9


class FrameView(NamedTuple):
    """One 30 Hz MSS frame (views into the span's arrays)."""

    t_ns: int
    counter: int
    accel_counts: np.ndarray
    gyro_rad_s: np.ndarray


# One 3 Hz housekeeping sample: its time and every channel of channels.py by name (an M-wide
# channel as an array, a scalar one as a float).
HousekeepingView = NamedTuple("HousekeepingView", [("t_ns", int)] + [(c.name, np.ndarray if c.width == "M" else float)
                                                                      for c in CHANNELS])
HousekeepingView.__doc__ = "One 3 Hz housekeeping sample: its time and every channel (channels.py) by name."
# a channel added later (the table's last) is nan where a producer does not give it
HousekeepingView.__new__.__defaults__ = tuple(float("nan") for c in CHANNELS if c.optional)


def housekeeping_view(hk: "Series", i: int) -> HousekeepingView:
    """Sample i of a Housekeeping series."""
    return HousekeepingView(int(hk.t_ns[i]), **{c.name: getattr(hk, c.name)[i] if c.width == "M"
                                                 else float(getattr(hk, c.name)[i]) for c in CHANNELS})


@dataclass
class Telemetry:
    """A span of a pass: MSS frames, housekeeping and events (no truth)."""

    frames: Series
    housekeeping: Series
    events: list[Event] = field(default_factory=list)
    aux: Series | None = None  # auxiliary channels (a flywheel's speed), None when the source has none

    @property
    def accel_names(self) -> tuple[str, ...]:
        """Accelerometer names, column order of M-wide columns."""
        return self.frames.accel_names or self.housekeeping.accel_names

    def frame_views(self) -> Iterator[FrameView]:
        """Frames one by one."""
        f = self.frames
        t, c, a, g = f.t_ns, f.counter, f.accel_counts, f.gyro_rad_s
        for i in range(len(f)):
            yield FrameView(int(t[i]), int(c[i]), a[i], g[i])

    def records(self) -> Iterator[FrameView | HousekeepingView | Event]:
        """All streams merged in time order (events, then housekeeping, then frames at a tie)."""
        hk = self.housekeeping
        ev = sorted(self.events, key=lambda e: e.t_ns)
        t_hk = hk.t_ns
        i_hk = i_ev = 0
        n_hk, n_ev = len(hk), len(ev)
        for fv in self.frame_views():
            while i_ev < n_ev and ev[i_ev].t_ns <= fv.t_ns:
                yield ev[i_ev]
                i_ev += 1
            while i_hk < n_hk and t_hk[i_hk] <= fv.t_ns:
                yield housekeeping_view(hk, i_hk)
                i_hk += 1
            yield fv
        for e in ev[i_ev:]:
            yield e
        for i in range(i_hk, n_hk):
            yield housekeeping_view(hk, i)

    def between(self, start_ns: int | None = None, end_ns: int | None = None) -> "Telemetry":
        """The part of the span with start_ns <= t < end_ns."""
        ev = [e for e in self.events if (start_ns is None or e.t_ns >= start_ns)
              and (end_ns is None or e.t_ns < end_ns)]
        return Telemetry(self.frames.between(start_ns, end_ns), self.housekeeping.between(start_ns, end_ns), ev,
                         None if self.aux is None else self.aux.between(start_ns, end_ns))

    @classmethod
    def concat(cls, parts: list["Telemetry"], accel_names: tuple[str, ...] = ()) -> "Telemetry":
        """Join consecutive spans."""
        auxes = [p.aux for p in parts if p.aux is not None]
        return cls(Series.concat([p.frames for p in parts], "MssFrames", accel_names),
                   Series.concat([p.housekeeping for p in parts], "Housekeeping", accel_names),
                   [e for p in parts for e in p.events],
                   Series.concat(auxes, "Auxiliary", auxes[0].accel_names) if auxes else None)
