"""Named parts of an array: one table of (name, width) laid end to end along one axis.

An array that crosses a function boundary is described by one such table, and both sides index
it through the table, never by position: the filter's counter rows, the kernel's per-update
inputs, the housekeeping columns. A new part is one entry of its table; its start, its slice,
its view and its packing follow from it.

    STATS = Parts([("accepted", 1, "updates accepted"), ("rejected", 1, "updates gated"), ...])
    STATS.start("rejected")            # 1
    STATS.of(stats, "rejected", 0)     # stats[1] (a view)
    STATS.view(stats, 0).rejected      # the same, as a NamedTuple of every part's view
    STATS.pack({"accepted": a, ...})   # (N, width), every part where it belongs
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, NamedTuple

import numpy as np

__all__ = ["Part", "Parts"]


@dataclass(frozen=True)
class Part:
    """One named part: its width along the axis and what it holds (with its unit)."""

    name: str
    width: int
    doc: str = ""


class Parts:
    """A table of named parts laid end to end along one axis of an array."""

    def __init__(self, parts: Iterable[Part | tuple], title: str = "Parts") -> None:
        self.parts: tuple[Part, ...] = tuple(p if isinstance(p, Part) else Part(*p) for p in parts)
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"{title}: a part is named twice in {names}")
        self.title = title
        self.slices: dict[str, slice] = {}
        i = 0
        for p in self.parts:
            if p.width < 0:
                raise ValueError(f"{title}: part {p.name!r} has a negative width")
            self.slices[p.name] = slice(i, i + p.width)
            i += p.width
        self.width = i
        self._view_type = None

    @property
    def _view(self):
        # built on first use: a NamedTuple class costs a class creation, and most tables never view
        if self._view_type is None:
            self._view_type = NamedTuple(self.title, [(n, np.ndarray) for n in self.names])
        return self._view_type

    @property
    def names(self) -> tuple[str, ...]:
        """The parts' names, in order."""
        return tuple(p.name for p in self.parts)

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def _slice(self, name: str) -> slice:
        try:
            return self.slices[name]
        except KeyError:
            raise KeyError(f"{self.title} has no part {name!r}; it has {', '.join(self.names)}") from None

    def start(self, name: str) -> int:
        """Where a part starts."""
        return self._slice(name).start

    def slice(self, name: str) -> slice:
        """A part's slice along the axis."""
        return self._slice(name)

    def of(self, array: np.ndarray, name: str, axis: int = -1) -> np.ndarray:
        """A part of the array along `axis` (a view)."""
        a = np.asarray(array)
        self._check(a, axis)
        idx = [slice(None)] * a.ndim
        idx[axis] = self._slice(name)
        return a[tuple(idx)]

    def row(self, array: np.ndarray, name: str, axis: int = 0) -> np.ndarray:
        """A part of width 1, with the axis dropped (a view): counters rows, scalar columns."""
        sl = self._slice(name)
        if sl.stop - sl.start != 1:
            raise ValueError(f"{self.title}: part {name!r} is {sl.stop - sl.start} wide, not one")
        return np.take(self.of(array, name, axis), 0, axis=axis)

    def view(self, array: np.ndarray, axis: int = -1, squeeze: bool = False):
        """Every part of the array as a NamedTuple of views (squeeze: parts one wide lose the axis)."""
        return self._view(*[(np.take(self.of(array, n, axis), 0, axis=axis)
                             if squeeze and p.width == 1 else self.of(array, n, axis))
                            for n, p in zip(self.names, self.parts)])

    def split(self, array: np.ndarray, axis: int = -1) -> dict[str, np.ndarray]:
        """name -> view of each part along `axis`."""
        return {n: self.of(array, n, axis) for n in self.names}

    def pack(self, values: Mapping[str, np.ndarray], rows: int, fill: float | None = None) -> np.ndarray:
        """(rows, width): each part's values (rows, width) or (rows,) in its place. A part missing from
        `values` takes `fill`; without a fill, a missing part is an error naming it."""
        unknown = set(values) - set(self.slices)
        if unknown:
            raise KeyError(f"{self.title} has no part {sorted(unknown)[0]!r}; it has {', '.join(self.names)}")
        out = np.empty((rows, self.width))
        for p in self.parts:
            sl = self.slices[p.name]
            if p.name in values:
                v = np.asarray(values[p.name], float)
                out[:, sl] = v.reshape(rows, p.width) if v.ndim == 1 and p.width == 1 else v
            elif fill is not None:
                out[:, sl] = fill
            else:
                raise KeyError(f"{self.title}: no values for part {p.name!r}")
        return out

    def _check(self, a: np.ndarray, axis: int) -> None:
        if a.ndim == 0 or a.shape[axis] != self.width:
            raise ValueError(f"{self.title}: an array of shape {a.shape} does not hold its {self.width} "
                             f"along axis {axis}")

    def __repr__(self) -> str:
        return f"{self.title}(" + ", ".join(f"{p.name}[{p.width}]" for p in self.parts) + ")"
