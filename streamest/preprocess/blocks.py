"""Causal block building: the EKF's updates from telemetry spans, for replay and the live monitor alike.

From each span of frames and housekeeping, with nothing from the future: duplicated or
out-of-order frames dropped; housekeeping held from its latest sample (Eq. 1's temperatures, the
causal dip deficit, dT/dt from past samples); each gyro frame paired with the accelerometer
counts the 3 Hz low-pass delays by `lag_frames`; the switch-on transient withheld (after an
`mss_on` event, and at the first frame of a pass where its first switch_on.DECIDE_S seconds show
the heating: withheld while that is being seen); block means of `average_frames` frames; the
housekeeping at each block's middle; and the firings' settling, during which the accelerometers
are withheld and the process noise boosted. The builder carries what a span leaves to the next.

Housekeeping rows are the columns of housekeeping.py's table (the channels, the dip deficit, the
temperatures' rates and, where a model's traced terms need them, the dynamics: the channels'
causal rates and lags), read by name.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from ..config.body import Body
from ..model.sensor_output import lowpass_group_delay_s
from ..telemetry.frames import Series, Telemetry
from . import convert, dips, hk_dynamics, housekeeping, rates, revolution_phase, switch_on
from .pipeline import RESTART_GAP_S


def lag_frames(body: Body) -> int:
    """The 3 Hz low-pass's group delay in frames: each gyro frame pairs with the accelerometers this many later."""
    a0 = body.accelerometers[0]
    return int(round(lowpass_group_delay_s(a0.lowpass_hz, body.sample_rate_hz, a0.lowpass_order) * body.sample_rate_hz))


@dataclass
class Blocks:
    """One span's updates: block means and masks, and what they were built from."""

    frames: Series  # the frames used (duplicates dropped)
    starts: np.ndarray  # (B,) index of each block's first frame in `frames`
    block: np.ndarray  # (B,) absolute block numbers (frame counter // average_frames)
    t_s: np.ndarray  # (B,) block mean times
    accel_m_s2: np.ndarray  # (B, M) after Eq. 1, lag-paired
    accel_ok: np.ndarray  # (B, M) usable: not saturated, not withheld (switch-on, settling)
    gyro_rad_s: np.ndarray  # (B, 3) gyro axes
    gyro_ok: np.ndarray  # (B, 3)
    hk_rows: np.ndarray  # (B, housekeeping.width) housekeeping at the block middles, by housekeeping.columns
    boost: np.ndarray  # (B,) 1 through a firing and its settling
    freeze: np.ndarray  # (B,) 1 during the switch-on transient
    restarted: bool  # a new pass after a gap longer than RESTART_GAP_S
    housekeeping: Series
    deficit: np.ndarray  # the housekeeping's causal dip deficit, V (for the revolution phase)


@dataclass
class BlockBuilder:
    """Builds Blocks span by span, carrying the housekeeping and event history between spans."""

    body: Body
    average_frames: int
    switch_on_s: float  # accelerometers withheld this long after a switch-on
    settle_s: float  # and after a firing
    use_accelerometers: bool = True
    hk_last: np.ndarray | None = None  # the latest housekeeping row
    dip_history: tuple | None = None  # the bus-voltage tail that the causal dip baseline needs
    hk_prev: tuple | None = None  # (t_s, row) of the latest housekeeping sample, for the interpolation
    temperature_history: tuple | None = None  # the temperature tail that the causal dT/dt needs
    # the housekeeping's lags and rates, carried on; None: not computed (no term of the model needs them,
    # and the EKF's per-span path does not pay for them)
    dynamics: hk_dynamics.HkDynamics | None = None
    switch_on_at_s: float = np.nan  # the latest MSS switch-on
    candidate_s: float = np.nan  # a pass's first frame, not yet decided a switch-on or not (switch_on.py)
    candidate_hk: tuple = ((), ())  # its housekeeping so far: (t_s, accelerometer temperatures) pieces
    firings: list = field(default_factory=list)  # (t_s, duration_s) of firings whose settling is not over
    phase: revolution_phase.PhaseTracker = field(default_factory=revolution_phase.PhaseTracker)
    duplicates: int = 0  # frames dropped as duplicated or out of order
    _decided_at: float = np.nan  # the end of the last candidate's window

    def build(self, tel: Telemetry, t_last: float, lookahead: np.ndarray | None = None,
              hk_ahead=None) -> Blocks | None:
        """The span's blocks after the frame filtered last (t_last, s; nan: none yet); None without frames.

        lookahead: the first accelerometer counts of the held-back tail (the last frames' lag
        partners); hk_ahead: its housekeeping (the next sample, for the interpolation)."""
        body = self.body
        f, hk = tel.frames, tel.housekeeping
        # Duplicated or out-of-order frames (at or before the last one filtered) are dropped and counted.
        if len(f):
            keep = np.ones(len(f), bool)
            if not np.isnan(t_last):
                keep &= f.t_s > t_last + 1e-6
            keep[1:] &= np.diff(f.t_ns) > 0
            if not keep.all():
                self.duplicates += int((~keep).sum())
                f = f.take(keep)
        if not len(f):
            return None
        m = body.n_accel
        t = f.t_s
        # Housekeeping held from its latest sample at or before each frame (causal).
        deficit = np.zeros(0)
        if len(hk):
            deficit, self.dip_history = dips.causal_deficit(hk.t_s, hk.bus_voltage_V, self.dip_history)
            # dT/dt from past samples only (the trailing slope, the dips' imprint on the readouts
            # fitted alongside), for the thermal-lag effect
            slope, self.temperature_history = rates.causal_slope(hk.t_s, hk.accel_temperature_degC, deficit,
                                                                 self.temperature_history)
            rows_hk = housekeeping.rows(hk, deficit, slope, self.dynamics)
            hk_t, hk_all = self._samples(hk, rows_hk, hk_ahead)
        else:
            rows_hk = np.zeros((0, housekeeping.width(m, self.dynamics is not None)))
        idx = np.searchsorted(hk.t_ns, f.t_ns, side="right") - 1 if len(hk) else np.full(len(t), -1)
        if self.hk_last is None and len(rows_hk):
            self.hk_last = rows_hk[0]
        default = self.hk_last if self.hk_last is not None else housekeeping.default_row(body, self.dynamics is not None)
        rows = np.where((idx >= 0)[:, None], rows_hk[np.maximum(idx, 0)] if len(rows_hk) else default, default)
        if len(rows_hk):  # the latest sample, used or not: the next span's first frames come after it
            self.hk_last = rows_hk[-1]
        # The 3 Hz low-pass delays the accelerometers by ~0.07 s (lag frames): pair each gyro frame
        # with the accelerometer counts that many frames later, the last ones from `lookahead` (the
        # first counts of the tail run_span holds back); converted with the gyro frame's housekeeping.
        lag = lag_frames(body)
        limit = np.array([x.counts_limit for x in body.accelerometers])
        counts = f.accel_counts
        have = np.ones(len(t), bool)
        if lag:
            ahead = np.zeros((0, m), counts.dtype) if lookahead is None else np.asarray(lookahead)[:lag]
            counts = np.vstack([counts[lag:], ahead, np.zeros((lag, m), counts.dtype)])[:len(t)]
            have[min(len(t), max(len(t) - lag, 0) + len(ahead)):] = False
        a = convert.to_m_s2(counts, housekeeping.table_of(rows, m).of(rows, "accel_temperature_degC"), body)
        a_ok = (np.abs(counts) < limit[None, :]) & have[:, None]
        # The switch-on heating transient is not in the model: no accelerometer updates during it.
        ons = [e.t_s for e in tel.events if e.kind == "mss_on"]
        restarted = bool(not np.isnan(t_last) and t[0] - t_last > RESTART_GAP_S)
        if (np.isnan(t_last) or restarted) and self.switch_on_s > 0:  # 0: a body without a switch-on transient
            self.candidate_s, self.candidate_hk = float(t[0]), ((), ())
        if switch_on.has_event(self.candidate_s, ons):
            self.candidate_s = np.nan  # the event says it
        pending = np.zeros(len(t), bool)
        if not np.isnan(self.candidate_s):
            ons.extend(self._decide(hk, t))
            # Withheld while it is being seen: to the window's end, or the span's while undecided.
            pending = np.ones(len(t), bool) if not np.isnan(self.candidate_s) else t < self._decided_at
        for t_on in ons:
            self.switch_on_at_s = max(t_on, self.switch_on_at_s) if not np.isnan(self.switch_on_at_s) else t_on
        switching_on = pending.copy()
        if not np.isnan(self.switch_on_at_s):
            switching_on |= (t >= self.switch_on_at_s) & (t < self.switch_on_at_s + self.switch_on_s)
        a_ok &= ~switching_on[:, None]
        g = f.gyro_rad_s.astype(float)
        g_ok = np.isfinite(g)
        # Average blocks of `average_frames` frames: the 3 Hz low-pass leaves 30 Hz samples correlated,
        # so block means are nearly independent (consistent NIS) at a tenth of the updates.
        nb = self.average_frames
        blk = (f.counter.astype(np.int64) // nb)
        starts = np.flatnonzero(np.r_[True, blk[1:] != blk[:-1]])
        ends = np.r_[starts[1:], len(t)]
        cnt_a = np.add.reduceat(a_ok.astype(float), starts, axis=0)
        a = np.add.reduceat(np.where(a_ok, a, 0.0), starts, axis=0) / np.maximum(cnt_a, 1)
        a_ok = cnt_a >= max(1, nb // 2)
        cnt_g = np.add.reduceat(g_ok.astype(float), starts, axis=0)
        g = np.add.reduceat(np.where(g_ok, g, 0.0), starts, axis=0) / np.maximum(cnt_g, 1)
        g_ok = cnt_g >= max(1, nb // 2)
        t = np.add.reduceat(t, starts) / (ends - starts)
        rows = rows[starts]
        if len(hk):
            # The regressors at each block's middle, interpolated between the housekeeping samples
            # (the next one from the held-back tail). Held from the block's first sample, the dip
            # shift came 0.15 s late: at 0.6 rad/s its late edges left a once-per-revolution residual
            # of 1-2e-6 m/s^2 (docs/method.md, the sun heating). All columns alike, so that the dips
            # in V - nominal keep the dip term's timing.
            rows = np.column_stack([np.interp(t, hk_t, hk_all[:, k]) for k in range(hk_all.shape[1])])
        freeze = switching_on[starts].astype(float)
        self.firings += [(e.t_s, e.duration_s) for e in tel.events if e.kind == "thruster"]
        self.firings = [(te, de) for te, de in self.firings if te + de + self.settle_s > t[0] - 1.0]
        boost = np.zeros(len(t))
        for te, de in self.firings:
            boost[(t >= te - 1.0) & (t < te + de + self.settle_s)] = 1.0
        # Through a firing and the slosh after it the accelerometers see what the model lacks (the
        # liquid's motion): the gyros carry the rate, and the c.m. is free to move to its new place.
        a_ok &= (boost == 0)[:, None]
        if not self.use_accelerometers:
            a_ok[:] = False
        return Blocks(f, starts, blk[starts], t, np.ascontiguousarray(a), a_ok, g, g_ok, rows, boost, freeze,
                      restarted, hk, deficit)

    def _decide(self, hk, t: np.ndarray) -> list[float]:
        """Gather the candidate's housekeeping; once the frames pass its window, decide: [candidate] if a switch-on."""
        c = self.candidate_s
        if len(hk):
            sel = (hk.t_s >= c) & (hk.t_s <= c + switch_on.DECIDE_S)
            ts, Ts = self.candidate_hk
            self.candidate_hk = (ts + (hk.t_s[sel],), Ts + (hk.accel_temperature_degC[sel],))
        if t[-1] <= c + switch_on.DECIDE_S:
            return []
        ts, Ts = self.candidate_hk
        m = self.body.n_accel
        warm = switch_on.is_switch_on(np.concatenate(ts) if ts else np.zeros(0),
                                      np.vstack(Ts) if Ts else np.zeros((0, m)), c)
        self._decided_at = c + switch_on.DECIDE_S
        self.candidate_s, self.candidate_hk = np.nan, ((), ())
        return [c] if warm else []

    def copy(self) -> "BlockBuilder":
        """An independent copy (the smoother's checkpoints)."""
        c = copy.copy(self)
        c.firings = list(self.firings)
        c.phase = copy.copy(self.phase)
        c.dynamics = copy.deepcopy(self.dynamics)
        return c

    def sun_azimuth(self, b: Blocks) -> np.ndarray:
        """The sun's azimuth in the spin plane at each block (revolution_phase), causally; nan where not known yet."""
        spin = b.gyro_rad_s @ np.linalg.pinv(self.body.gyro.axes).T[:, 1]
        hk = b.housekeeping
        return revolution_phase.causal_sun_azimuth(b.t_s, spin, hk.t_s if len(hk) else np.zeros(0),
                                                   b.deficit if len(hk) else np.zeros(0), self.phase)

    def _samples(self, hk, rows: np.ndarray, hk_ahead) -> tuple[np.ndarray, np.ndarray]:
        """(t_s, rows) to interpolate the housekeeping on: the previous piece's last sample, these, and
        the next one (its deficit and dT/dt from the histories these leave, as the next span will
        compute them)."""
        t = hk.t_s
        near = 2.0  # s: samples further apart are not interpolated across (a gap)
        if self.hk_prev is not None and t[0] - self.hk_prev[0] < near:
            t, rows = np.r_[self.hk_prev[0], t], np.vstack([self.hk_prev[1], rows])
        self.hk_prev = (float(hk.t_s[-1]), rows[-1])
        if hk_ahead is not None and len(hk_ahead) and hk_ahead.t_s[0] - t[-1] < near:
            a = hk_ahead.take(np.arange(len(hk_ahead)) < 1)
            d, _ = dips.causal_deficit(a.t_s, a.bus_voltage_V, self.dip_history)
            slope, _ = rates.causal_slope(a.t_s, a.accel_temperature_degC, d, self.temperature_history)
            t, rows = np.r_[t, a.t_s], np.vstack([rows, housekeeping.rows(a, d, slope, self.dynamics, commit=False)])
        return t, rows
