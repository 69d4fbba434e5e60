"""Cutting a stream of telemetry spans into the pieces a causal estimator filters, however it was cut.

A span's last second waits for the next span (held back), so that averaging blocks, the
accelerometers' lag and a firing's lead never straddle a span boundary, and a long gap inside a
span cuts it where a new pass starts: the pieces, and so the estimates, do not depend on how the
telemetry was cut into spans (a recording's chunks, a link's datagrams). Each piece comes with
what it may look at past its end: the held-back tail's first accelerometer counts (the last
frames' lag partners), its housekeeping and its auxiliary channels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.body import Body
from ..telemetry.frames import Series, Telemetry
from .blocks import lag_frames
from .pipeline import RESTART_GAP_S

HOLD_S = 1.0  # a firing's settling starts 1 s before its event: frames this close to a span's end wait


@dataclass(frozen=True)
class Piece:
    """One piece to filter: its telemetry, and what it may read past its end."""

    tel: Telemetry
    lookahead: np.ndarray | None = None  # the held-back tail's first accelerometer counts
    hk_ahead: Series | None = None  # the tail's housekeeping (the next sample, for the interpolation)
    aux_ahead: Series | None = None  # the tail's auxiliary channels (a speed channel read through its lag)


@dataclass
class SpanStream:
    """Turns spans into pieces (pieces()), holding back each span's tail until the next (or the end)."""

    body: Body
    average_frames: int
    pending: Telemetry | None = None  # the previous span's tail, held back

    def pieces(self, tel: Telemetry, t_last: float, final: bool = False) -> list[Piece]:
        """The pieces of this span after the held-back tail of the last, given the time of the frame
        filtered last (t_last, s; nan: none yet); final: the end of the telemetry, nothing held back."""
        if self.pending is not None:
            tel = Telemetry.concat([self.pending, tel], self.body.accel_names)
            self.pending = None
        if not final:
            tel, self.pending = _split(tel, self._hold_from_ns(tel.frames, t_last))
        t_all = tel.frames.t_ns
        # The held-back tail's first counts complete the last frames' accelerometer pairs, unless a
        # new pass starts there.
        held = self.pending.frames if self.pending is not None else None
        ahead = Piece(tel)
        if held is not None and len(held) and len(t_all) and held.t_ns[0] - t_all[-1] <= RESTART_GAP_S * 1e9:
            ahead = Piece(tel, held.accel_counts[:lag_frames(self.body)], self.pending.housekeeping, self.pending.aux)
        cuts = np.flatnonzero(np.diff(t_all) > RESTART_GAP_S * 1e9) + 1 if len(t_all) > 1 else []
        if not len(cuts):
            return [ahead]
        # Events before the first frame go with the first piece, those after the last with the last.
        edges = [None] + [int(t_all[i]) for i in cuts] + [None]
        out = []
        for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            part = tel.between(a, b)
            last = k == len(edges) - 2
            out.append(Piece(part, ahead.lookahead, ahead.hk_ahead, ahead.aux_ahead) if last else Piece(part))
        return out

    def _hold_from_ns(self, frames, t_last: float) -> float:
        """Where the span's held-back tail starts (ns): the averaging block that holds the last frame
        whose accelerometer partner (the lag) or whose firing (HOLD_S) may still be in the next span."""
        n = len(frames)
        if n == 0:
            return -np.inf
        t = frames.t_ns
        j = min(n - lag_frames(self.body), int(np.searchsorted(t, t[-1] - HOLD_S * 1e9)))
        if j <= 0:
            return -np.inf
        blk = frames.counter.astype(np.int64) // self.average_frames
        i0 = j
        while i0 > 0 and blk[i0 - 1] == blk[j]:
            i0 -= 1
        # A new pass takes its rate from its first second of gyro frames (restart): it waits until
        # that second is whole, whatever the cut.
        gap = RESTART_GAP_S * 1e9
        starts = np.flatnonzero(np.diff(t) > gap) + 1
        if not np.isnan(t_last) and t[0] - t_last * 1e9 > gap:
            starts = np.r_[0, starts]
        if len(starts) and starts[-1] < i0 < starts[-1] + int(self.body.sample_rate_hz):
            i0 = int(starts[-1])
        return float(t[i0]) if i0 > 0 else -np.inf


def _split(tel: Telemetry, cut_ns: float) -> tuple[Telemetry, Telemetry]:
    """(before, from) the cut, by sample time (masks: a link may deliver frames out of order).

    The events all go with the part filtered now, if it has frames: a firing's settling starts
    HOLD_S before its event, and those frames may be on either side of the cut.
    """
    f, hk, x = tel.frames, tel.housekeeping, tel.aux
    fa, ha = f.t_ns < cut_ns, hk.t_ns < cut_ns
    xa = None if x is None else x.t_ns < cut_ns
    now = bool(fa.any())
    return (Telemetry(f.take(fa), hk.take(ha), list(tel.events) if now else [], None if x is None else x.take(xa)),
            Telemetry(f.take(~fa), hk.take(~ha), [] if now else list(tel.events), None if x is None else x.take(~xa)))
