"""Free-flight detection: the stretch in which a 3-axis accelerometer reads only rigid-body kinematics.

A body in free fall (no hand, no table, drag neglected) has zero specific force at its c.m., so a
triad at r from the c.m. reads Eq. 16 with sigma0 = 0 and a fixed c.m.:

    f = Omega' x r + Omega x (Omega x r)

linear in r. The detector low-passes rate and specific force (zero phase, so that the window's
edges are not delayed; the default 40 Hz removes a flywheel's vibration), differentiates the rate,
fits r by least squares, and takes the longest run of samples whose residual |f - model| is within
a threshold (a hand's push or a catch is a force of its own; at rest the triad reads 1 g, which no
rotation explains). Fit and run are iterated until the run stops changing. A run that reaches the
last `end_guard_s` of the log is taken to the log's end, where the filtered derivative is unreliable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from .lowpass import lowpass_with_rate

from ..model.kinematics import specific_force


# The detector's zero-phase 40 Hz filter spreads the release (and a catch) over about 1 / 40 s, so
# its window's first frames may still carry the hand: an estimator fitting the rigid-body model
# leaves this much out at the start, and at an end the detector found (a catch), none at the
# log's end. Over the whole window, the EKF's first pass on LOG00107 needs a torque of 70 rad/s^2
# times C in its first 50 ms, and LOG00126 is not followed (mean NIS 21). Chosen on the
# calibration sets' throws alone (first pass, mean NIS over the 15 throws, margins 0-50 ms):
# 2.83 at 0 ms (max 21), 1.24-1.34 at 10-20 ms, 1.21 at 30 ms (max 1.6, the lowest), 1.29 at
# 50 ms; re-checked with the speed channel's lag (preprocess/rotor_speed.py): 2.30 at 0 ms (max
# 10.1), 1.04 at 10 ms, 1.02 at 30 and 50 ms. The objects are not the criterion: leave one grid
# object out (benchmarks/bench_holdout.py) now prefers 0-10 ms, where a calibration throw is
# followed at a NIS of 10 (docs/method.md, the open question of issue 22).
RELEASE_S = 0.03


def estimation_window_s(window_s: tuple[float, float] | None, end_reason: str | None) -> tuple[float, float] | None:
    """The part of a detected free flight (start, end), s, that the EKF fits: RELEASE_S in from
    the release, and from an end the detector found (a catch), none from the log's end."""
    if window_s is None:
        return None
    start, end = window_s
    margin_end = 0.0 if end_reason == "end of log" else RELEASE_S
    if end - margin_end - (start + RELEASE_S) <= RELEASE_S:
        return window_s  # trimmed, under RELEASE_S would be left: the whole window, as detected
    return start + RELEASE_S, end - margin_end


def recording_window_s(rec) -> tuple[float, float] | None:
    """estimation_window_s of an imported recording's free flight (telemetry.mcap_io.Recording); None without one."""
    return estimation_window_s(rec.free_flight_s(), rec.free_flight_end_reason())


class FreeFlightError(ValueError):
    """No free flight could be found (the message says what was looked for)."""


@dataclass(frozen=True)
class FreeFlight:
    """A detected free-flight window (times in the log's clock, s) and the fit that found it."""

    start_s: float
    end_s: float
    end_reason: str  # "end of log" or "residual above threshold"
    lever_arm_m: np.ndarray  # r: the triad's position relative to the c.m., the triad's axes
    residual_rms_m_s2: float
    samples: int
    iterations: int

    @property
    def duration_s(self) -> float:
        """Length of the window, s."""
        return self.end_s - self.start_s

    def to_dict(self) -> dict:
        """A JSON-ready description (for the recording's import metadata)."""
        return {"start_s": self.start_s, "end_s": self.end_s, "duration_s": self.duration_s,
                "end_reason": self.end_reason, "lever_arm_m": self.lever_arm_m.tolist(),
                "residual_rms_m_s2": self.residual_rms_m_s2, "samples": self.samples,
                "iterations": self.iterations}


def rigid_body_regressor(rate_rad_s: np.ndarray, rate_dot_rad_s2: np.ndarray) -> np.ndarray:
    """A(t) with f = A(t) r for a point at r from a fixed c.m. (Eq. 16, sigma0 = 0): (N, 3, 3)."""
    cols = specific_force(np.eye(3), np.zeros(3), rate_rad_s, rate_dot_rad_s2)  # (N, point, component)
    return np.transpose(cols, (0, 2, 1))


def _longest_run(ok: np.ndarray) -> tuple[int, int]:
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if not len(starts):
        return 0, 0
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])


def detect_free_flight(t_s: np.ndarray, rate_rad_s: np.ndarray, specific_force_m_s2: np.ndarray, *,
                       threshold_m_s2: float = 2.5, lowpass_hz: float = 40.0, seed_rate_rad_s: float = 5.0,
                       end_guard_s: float = 0.03, min_duration_s: float = 0.1,
                       max_iterations: int = 20) -> FreeFlight:
    """The longest window in which the triad's specific force is rigid-body kinematics alone."""
    t = np.asarray(t_s, float)
    w = np.asarray(rate_rad_s, float)
    f = np.asarray(specific_force_m_s2, float)
    if len(t) < 64:
        raise FreeFlightError(f"{len(t)} samples: too few to look for a free flight")
    fs = 1.0 / float(np.median(np.diff(t)))
    if lowpass_hz >= fs / 2:
        raise FreeFlightError(f"lowpass_hz {lowpass_hz} is not below the Nyquist frequency {fs / 2:.1f} Hz")
    w_lp, dw_lp = lowpass_with_rate(t, w, lowpass_hz)  # jittered intervals read onto a uniform grid
    f_lp = lowpass_with_rate(t, f, lowpass_hz)[0]
    A = rigid_body_regressor(w_lp, dw_lp)
    mask = np.linalg.norm(w_lp, axis=1) > seed_rate_rad_s
    if mask.sum() < 32:
        raise FreeFlightError(f"the body never turns faster than {seed_rate_rad_s} rad/s "
                              "(seed_rate_rad_s): no throw to look at")
    # The seed holds the throw's swing as well as the flight: trim it to its better-fitting half
    # first, so that the hand's force does not set the first lever arm.
    r = np.linalg.lstsq(A[mask].reshape(-1, 3), f_lp[mask].reshape(-1), rcond=None)[0]
    e = np.linalg.norm(f_lp - A @ r, axis=1)
    mask &= e <= np.median(e[mask])
    a = b = 0
    for it in range(1, max_iterations + 1):
        r = np.linalg.lstsq(A[mask].reshape(-1, 3), f_lp[mask].reshape(-1), rcond=None)[0]
        e = np.linalg.norm(f_lp - A @ r, axis=1)
        a, b = _longest_run(e <= threshold_m_s2)
        if b - a < 32:
            raise FreeFlightError(f"no stretch of the log is rigid-body motion within {threshold_m_s2} m/s^2 "
                                  f"(threshold_m_s2); the best fit leaves {np.median(e[mask]):.2f} m/s^2")
        new = np.zeros_like(mask)
        new[a:b] = True
        if np.array_equal(new, mask):
            break
        mask = new
    rms = float(np.sqrt(np.mean(e[a:b] ** 2)))  # over the fitted run: the guard's edge is not fitted
    end_reason = "residual above threshold"
    if t[-1] - t[b - 1] <= end_guard_s:
        b, end_reason = len(t), "end of log"
    if t[b - 1] - t[a] < min_duration_s:
        raise FreeFlightError(f"the longest rigid-body stretch lasts {t[b - 1] - t[a]:.3f} s, "
                              f"under min_duration_s {min_duration_s} s")
    return FreeFlight(float(t[a]), float(t[b - 1]), end_reason, r, rms, b - a, it)
