"""Where the MSS switched on: an `mss_on` event, or a start the data shows as one.

The paper excludes the accelerometers' switch-on heating (about 500 s). A recording's first frame
and the end of a long gap are only candidates: a unit that was already warm (a recording that
starts mid-pass, such as case 1) has no transient, and withholding 500 s there loses good data.
The data decides: right after a switch-on the accelerometers heat at (T_op - T_cold)/tau, about
0.1 degC/s, falling to 5e-3 degC/s by 330 s, while in operation they drift by 1e-3 degC/s at most.
So a candidate is a switch-on when the median over sensors of the temperature slope over its
first DECIDE_S seconds exceeds WARMING_DEGC_S; without housekeeping there, nothing can tell, and
it is treated as one (the safe side). The batch pipeline and the EKF's causal blocks use the
same rule on the same samples, so both withhold the same stretches.
"""

from __future__ import annotations

import numpy as np

DECIDE_S = 60.0  # the housekeeping after a candidate that decides it (the EKF withholds this long to see it)
WARMING_DEGC_S = 0.01  # ten times the largest in-operation drift rate, a tenth of the switch-on heating
MIN_SAMPLES = 10


def has_event(t_s: float, event_times_s: list[float]) -> bool:
    """Whether an mss_on event falls within DECIDE_S of a candidate: then the event decides, not the data."""
    return any(abs(e - t_s) < DECIDE_S for e in event_times_s)


def warming_up(hk_t_s: np.ndarray, temperature_degC: np.ndarray, t_s: float) -> bool | None:
    """Whether the accelerometers heat up after t_s (median slope over [t_s, t_s + DECIDE_S] beyond
    WARMING_DEGC_S); None while fewer than MIN_SAMPLES housekeeping samples fall in that window."""
    t = np.asarray(hk_t_s, float)
    sel = (t >= t_s) & (t <= t_s + DECIDE_S)
    T = np.asarray(temperature_degC, float)[sel]
    if sel.sum() < MIN_SAMPLES:
        return None
    tt = t[sel] - t[sel].mean()
    ok = np.isfinite(T).all(axis=1)
    if ok.sum() < MIN_SAMPLES:
        return None
    slope = (tt[ok] @ (T[ok] - T[ok].mean(0))) / (tt[ok] @ tt[ok])
    return bool(np.median(slope) > WARMING_DEGC_S)


def is_switch_on(hk_t_s: np.ndarray, temperature_degC: np.ndarray, t_s: float) -> bool:
    """A candidate (first frame, end of a long gap) decided on the whole window: no housekeeping there counts as a switch-on."""
    w = warming_up(hk_t_s, temperature_degC, t_s)
    return True if w is None else w
