"""An internal rotor's speed from its speed channel, the channel's lag taken out.

A brushless motor's ESC measures the rotor's speed from the time between its commutations (six
per electrical revolution) and reports it late, by about one commutation interval: a fixed angle
of the rotor's turn (body.RotorChannel.speed_lag_rad), so a time lag_rad / w that is 7 ms at the
first reading (about 20 rad/s) and 0.1 ms at full speed. A constant time shift cannot stand in
for it (2-14 ms shifts raised the EKF's NIS, docs/method.md). Read late, the spin-up's reaction
h' = J_r w' comes before the speed that causes it: on the final set's five device throws the
EKF's mean NIS is 1.81 without the lag and 1.03 with it (7.60 and 2.44 with the noise measured
without the braking).

The speed at t is the channel's reading lag_rad / w ahead, w the reading at t (solved at the
reading ahead instead, tau = t + lag_rad / w(tau), the same throws' mean NIS was 1.08). Before a
start's first reading the ESC reports 0 while the rotor already turns: there the lag is that
first reading's own (the reading holds from lag_rad / w_1 before it was made). A reading below
half the channel's nominal first reading (body.RotorChannel.first_reading_rad_s) is none, and
each start's own first reading is read FIRST_READING_AFTER_S after the channel crosses that half:
a resampled channel rings around its steps (values of 1e-19 rad/s, below zero, and on the step's
edge), where the lowest reading would make the lag grow without bound.
"""

from __future__ import annotations

import numpy as np

FIRST_READING_AFTER_S = 1e-3  # past a resampled step's edge; the ESC holds its first reading 4-7 ms


def first_reading_rad_s(t_ns: np.ndarray, reading_rad_s: np.ndarray, nominal_rad_s: float) -> float:
    """The lowest of the channel's starts' first readings (rad/s); nominal_rad_s where it has none."""
    t = np.asarray(t_ns, float)
    w = np.abs(np.asarray(reading_rad_s, float))
    reads = w >= 0.5 * nominal_rad_s
    starts = np.flatnonzero(reads[1:] & ~reads[:-1]) + 1
    if reads[:1].any():
        starts = np.r_[0, starts]
    firsts = [float(np.interp(t[i] + FIRST_READING_AFTER_S * 1e9, t, w)) for i in starts]
    firsts = [f for f in firsts if f >= 0.5 * nominal_rad_s]
    return min(firsts) if firsts else nominal_rad_s


def rotor_speed_rad_s(t_query_ns: np.ndarray, t_ns: np.ndarray, reading_rad_s: np.ndarray,
                      lag_rad: float, first_reading_nominal_rad_s: float = 0.0) -> np.ndarray:
    """The rotor's speed (rad/s) at t_query_ns from a channel read lag_rad of its turn late (below
    its first reading, at the first reading's lag); beyond the channel's last sample the last
    reading holds."""
    t = np.asarray(t_ns, float)
    w = np.asarray(reading_rad_s, float)
    tq = np.asarray(t_query_ns, float)
    if not len(w):
        return np.zeros(len(tq))
    if lag_rad <= 0:
        return np.interp(tq, t, w)
    if first_reading_nominal_rad_s <= 0:
        raise ValueError("rotor_speed_rad_s: a lag needs the channel's nominal first reading (> 0 rad/s)")
    floor = first_reading_rad_s(t, w, first_reading_nominal_rad_s)
    ahead_ns = 1e9 * lag_rad / np.maximum(np.abs(np.interp(tq, t, w)), floor)
    return np.interp(tq + ahead_ns, t, w)


def channel_speed_rad_s(t_query_ns: np.ndarray, aux, channel: str, body) -> np.ndarray:
    """The rotor's speed (rad/s) at t_query_ns from the auxiliary series' `channel`, with the lag the
    body states for it (body.rotors; none stated: the channel as read)."""
    spec = body.rotors.get(channel)
    lag, first = (spec.speed_lag_rad, spec.first_reading_rad_s) if spec is not None else (0.0, 0.0)
    return rotor_speed_rad_s(t_query_ns, aux.t_ns, aux.value[:, aux.accel_names.index(channel)], lag, first)
