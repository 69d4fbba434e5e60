"""The sun's azimuth in the body's spin plane, from telemetry: the bus-voltage dips and the gyros.

The bus voltage dips once per revolution, centred where the -Z side (no solar array) faces the
sun (sim/power.py). Each dip's centre anchors the azimuth alpha = atan2(s_x, s_z) of the sun
direction s in tank axes at pi; between anchors the gyros carry it (alpha' = -Omega_y for a
spin about Y). This is the revolution phase that once-per-revolution effects (sun heating,
streamest/effects/) are regressed on.

Causal, for the EKF: a dip is known when it ends, so each block uses the latest dip that ended
before it; the gyro angle since that dip's centre comes from the blocks' rates. Until the first
dip, after a gap in the frames, and where a dip does not fall a whole number of revolutions after
the previous one (a pressure-valve dip, ANCHOR_TOL_RAD), the azimuth is nan.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .dips import DIP_THRESHOLD_V

ANCHOR_TOL_RAD = 0.5  # a dip's centre within this of a whole number of turns after the last: a sun dip
MAX_GAP_S = 2.0  # frames further apart: the gyro angle is lost with them, and so is the azimuth
TAIL_BLOCKS = 600  # (t, angle) kept for the dip centres that fall in an earlier span


@dataclass
class PhaseTracker:
    """What the causal azimuth carries from one span to the next."""

    dip_start_s: float = np.nan  # the first housekeeping sample of a dip still going on
    dip_last_on_s: float = np.nan  # its latest sample below the threshold
    dip_cut: bool = False  # it was on at the first sample or after a housekeeping gap: its start is unknown
    hk_last_s: float = np.nan  # the latest housekeeping sample seen
    anchor_s: float = np.nan  # the latest accepted dip centre
    anchor_angle_rad: float = np.nan  # the gyro angle at that centre
    pending: tuple = ()  # (centre_s, angle_rad) of a dip that disagreed with the anchor
    tail_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tail_angle_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    last_rate_rad_s: float = np.nan  # Omega_y of the tail's last block


def dip_centres(t_hk_s: np.ndarray, deficit_V: np.ndarray, tracker: PhaseTracker) -> tuple[np.ndarray, np.ndarray]:
    """(centre_s, known_at_s) of the dips that end in these housekeeping samples (tracker carries one still on)."""
    centres, known = [], []
    for t, on in zip(np.asarray(t_hk_s, float), np.asarray(deficit_V, float) > DIP_THRESHOLD_V):
        gap = not (t - tracker.hk_last_s <= MAX_GAP_S)  # also the very first sample
        tracker.hk_last_s = t
        if gap:
            tracker.dip_start_s = np.nan  # a dip cut by the gap has no centre
        if on:
            if np.isnan(tracker.dip_start_s):
                tracker.dip_start_s, tracker.dip_cut = t, gap
            tracker.dip_last_on_s = t
        elif not np.isnan(tracker.dip_start_s):
            if not tracker.dip_cut:
                centres.append(0.5 * (tracker.dip_start_s + tracker.dip_last_on_s))
                known.append(t)
            tracker.dip_start_s = tracker.dip_last_on_s = np.nan
    return np.asarray(centres), np.asarray(known)


def causal_sun_azimuth(t_s: np.ndarray, rate_y_rad_s: np.ndarray, t_hk_s: np.ndarray, deficit_V: np.ndarray,
                       tracker: PhaseTracker) -> np.ndarray:
    """The sun's azimuth in the body's X-Z plane (N,), rad, at block times t_s with rates Omega_y (N,), rad/s."""
    t = np.asarray(t_s, float)
    w = np.asarray(rate_y_rad_s, float)
    out = np.full(len(t), np.nan)
    if not len(t):
        return out
    # The gyro angle about Y, continuous with the tail (trapezoid between blocks).
    t_prev = tracker.tail_t_s[-1] if len(tracker.tail_t_s) else np.nan
    a_prev = tracker.tail_angle_rad[-1] if len(tracker.tail_angle_rad) else 0.0
    steps = np.diff(np.r_[t_prev if np.isfinite(t_prev) else t[0], t])
    gaps = steps > MAX_GAP_S
    w_prev = np.r_[w[0] if np.isnan(tracker.last_rate_rad_s) else tracker.last_rate_rad_s, w[:-1]]
    angle = a_prev + np.cumsum(np.where(gaps, 0.0, 0.5 * (w + w_prev) * steps))
    cut = np.flatnonzero(gaps)
    tt = np.r_[tracker.tail_t_s, t]
    aa = np.r_[tracker.tail_angle_rad, angle]
    centres, known = dip_centres(t_hk_s, deficit_V, tracker)
    # Events in time order: each dip becomes an anchor when known; a gap drops the anchor.
    j = 0
    bounds = np.searchsorted(t, known, side="left") if len(known) else np.zeros(0, int)
    for i0, i1 in _segments(len(t), bounds, cut):
        if i0 in cut:
            tracker.anchor_s = tracker.anchor_angle_rad = np.nan
        while j < len(known) and bounds[j] <= i0:
            _anchor(tracker, centres[j], tt, aa)
            j += 1
        if np.isfinite(tracker.anchor_s):
            out[i0:i1] = np.pi - (angle[i0:i1] - tracker.anchor_angle_rad)
    while j < len(known):
        _anchor(tracker, centres[j], tt, aa)
        j += 1
    keep = slice(max(0, len(tt) - TAIL_BLOCKS), None)
    tracker.tail_t_s, tracker.tail_angle_rad, tracker.last_rate_rad_s = tt[keep], aa[keep], float(w[-1])
    return np.mod(out + np.pi, 2 * np.pi) - np.pi


def _segments(n: int, bounds: np.ndarray, cut: np.ndarray) -> list[tuple[int, int]]:
    """[i0, i1) runs of blocks between anchor changes and gaps."""
    edges = np.unique(np.r_[0, bounds[(bounds > 0) & (bounds < n)], cut, n])
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _anchor(tracker: PhaseTracker, centre_s: float, tt: np.ndarray, aa: np.ndarray) -> None:
    """Take a dip's centre as the new anchor if it is a sun dip: a whole number of turns after the
    last anchor, or after the previous dip that disagreed (then the anchor itself was the odd one)."""
    if not len(tt) or centre_s < tt[0] or centre_s > tt[-1] + MAX_GAP_S:
        return
    angle = float(np.interp(centre_s, tt, aa))
    if np.isfinite(tracker.anchor_s) and not _whole_turns(angle - tracker.anchor_angle_rad):
        if not (tracker.pending and _whole_turns(angle - tracker.pending[1])):
            tracker.pending = (centre_s, angle)
            return
    tracker.anchor_s, tracker.anchor_angle_rad, tracker.pending = centre_s, angle, ()


def _whole_turns(turned_rad: float) -> bool:
    """At least one turn, and within ANCHOR_TOL_RAD of a whole number of them."""
    return abs(turned_rad) > np.pi and abs(turned_rad - 2 * np.pi * np.round(turned_rad / (2 * np.pi))) <= ANCHOR_TOL_RAD
