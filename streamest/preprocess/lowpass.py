"""A zero-phase low-pass and its time derivative on samples whose intervals may be jittered.

A digital filter assumes uniform sampling. A control loop's log (the tumbling body's, 4-4.5 kHz)
has intervals that vary by up to +-20 %: filtered as if uniform, the derivative of the rate was off
by the intervals' spread (14 % at +-20 %), which ended the free flight early and made the batch
inertia fit 20-80 % off on such logs. So a jittered series is read onto a uniform grid at its mean
rate, filtered and differentiated there, and read back at its own times.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt

JITTER_TOLERANCE = 0.01  # intervals whose spread (std / median) is below this are taken as uniform


def lowpass_with_rate(t_s: np.ndarray, x: np.ndarray, cutoff_hz: float, order: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """(x low-passed, its time derivative) at the samples' times t_s; x is (N,) or (N, K)."""
    t = np.asarray(t_s, float)
    x = np.asarray(x, float)
    one = x.ndim == 1
    x2 = x[:, None] if one else x
    dt = np.diff(t)
    if float(np.std(dt)) <= JITTER_TOLERANCE * float(np.median(dt)):
        y = sosfiltfilt(butter(order, cutoff_hz, fs=1.0 / float(np.median(dt)), output="sos"), x2, axis=0)
        dy = np.gradient(y, t, axis=0)
    else:
        fs = 1.0 / float(np.mean(dt))  # the grid at the mean rate: as many samples as the log has
        sos = butter(order, cutoff_hz, fs=fs, output="sos")
        t_u = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fs)) + 1) / fs
        y_u = sosfiltfilt(sos, _at(t_u, t, x2), axis=0)
        y, dy = _at(t, t_u, y_u), _at(t, t_u, np.gradient(y_u, t_u, axis=0))
    return (y[:, 0], dy[:, 0]) if one else (y, dy)


def _at(t_new: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Each column of x (samples at t) read at t_new, linearly."""
    return np.column_stack([np.interp(t_new, t, c) for c in x.T])
