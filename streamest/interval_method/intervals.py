"""Calibration data selection: near-steady intervals of an integer number of nutation periods.

The paper: periods of near-constant gyro rate without thruster activity, slosh transients and
overshoot excluded, cut into intervals of 150-1500 s covering an integer number of nutation
periods where feasible. Here: after each firing the data are excluded for SETTLE_S (the 60 s
slosh damped within five oscillations, plus the 60 s lag of the liquid's c.m.), likewise after a
tank opening (valve dip, leak onset) and during the switch-on heating; the rest is split at gaps
and tiled with intervals of about TARGET_CYCLES nutation periods.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.inertia import nutation_ratio

SETTLE_S = 600.0
TANK_SETTLE_S = 120.0
MIN_S, MAX_S = 150.0, 1500.0
TARGET_CYCLES = 3
MAX_SPIN_CHANGE_RAD_S = 5e-3  # over one interval; more is not "near-constant"
MIN_SPIN_RAD_S = 0.02  # below this the nutation period exceeds any interval


@dataclass
class Candidate:
    """A selected interval before fitting: frame index range and the reason for its length."""

    i0: int
    i1: int
    t0_s: float
    t1_s: float
    cycles: int  # 0 when the length is not a whole number of nutation periods
    nutation_guess_rad_s: float


@dataclass
class Selection:
    """The selected intervals and why the rest of the pass was left out (seconds per reason)."""

    candidates: list[Candidate]
    excluded_s: dict[str, float] = field(default_factory=dict)


def select(t_s: np.ndarray, rate_tank: np.ndarray, usable: np.ndarray, events: list, principal_moments: np.ndarray,
           principal_axes: np.ndarray, sample_rate_hz: float) -> Selection:
    """Near-steady intervals in a pass (frames t_s with rates rate_tank, rad/s)."""
    dt = 1.0 / sample_rate_hz
    quiet = usable.copy()
    excluded = {"switch_on": float((~usable).sum() * dt)}
    for e in events:
        if e.kind == "thruster":
            m = (t_s >= e.t_s - 5.0) & (t_s < e.t_s + e.duration_s + SETTLE_S)
            excluded["thrusters_and_slosh"] = excluded.get("thrusters_and_slosh", 0.0) + float((m & quiet).sum() * dt)
            quiet &= ~m
        elif e.kind == "tank_open":
            m = (t_s >= e.t_s - 5.0) & (t_s < e.t_s + TANK_SETTLE_S)
            excluded["tank_opening"] = excluded.get("tank_opening", 0.0) + float((m & quiet).sum() * dt)
            quiet &= ~m
    A, B, C = principal_moments
    s = nutation_ratio(A, B, C)
    # Runs of quiet frames without gaps.
    brk = np.flatnonzero((np.diff(t_s) > 1.5 * dt) | (quiet[1:] != quiet[:-1])) + 1
    bounds = np.concatenate([[0], brk, [len(t_s)]])
    out: list[Candidate] = []
    short = 0.0
    unsteady = 0.0
    for a, b in zip(bounds[:-1], bounds[1:]):
        if not quiet[a]:
            continue
        seg_s = (b - a) * dt
        spin = float(np.mean(rate_tank[a:b] @ principal_axes[:, 2]))
        if seg_s < MIN_S or abs(spin) < MIN_SPIN_RAD_S:
            short += seg_s
            continue
        n = abs(spin) * s
        period = 2 * np.pi / n
        cycles = max(TARGET_CYCLES, int(np.ceil(MIN_S / period)))
        if cycles * period > MAX_S:
            cycles = int(MAX_S // period)
        length = cycles * period if cycles else MAX_S
        k = int(round(length * sample_rate_hz))
        i = a
        while i + k <= b:
            w = np.linalg.norm(rate_tank[i:i + k], axis=1)
            per_block = int(10 * sample_rate_hz)  # 10 s means: gyro noise down to 3e-5 rad/s
            blocks = w[: (k // per_block) * per_block].reshape(-1, per_block).mean(axis=1)
            if np.ptp(blocks) > MAX_SPIN_CHANGE_RAD_S:
                unsteady += k * dt
            else:
                out.append(Candidate(i, i + k, float(t_s[i]), float(t_s[i + k - 1] + dt), cycles, float(np.sign(spin) * n)))
            i += k
        short += (b - i) * dt
    excluded["too_short_or_slow"] = short
    excluded["not_steady"] = unsteady
    return Selection(out, {k: round(v, 1) for k, v in excluded.items()})
