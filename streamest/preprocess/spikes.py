"""Telemetry spikes and saturated samples: found, flagged and bridged by interpolation."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter

SPIKE_SIGMA = 10.0  # a sample this many noise sigmas off its 9-sample running median is a spike
MEDIAN_SAMPLES = 9


def find_spikes(a_m_s2: np.ndarray, noise_m_s2: np.ndarray) -> np.ndarray:
    """Boolean (N, M): samples far from their running median (a median keeps manoeuvre steps)."""
    med = median_filter(a_m_s2, size=(MEDIAN_SAMPLES, 1), mode="nearest")
    return np.abs(a_m_s2 - med) > SPIKE_SIGMA * np.asarray(noise_m_s2)[None, :]


def bridge(a_m_s2: np.ndarray, bad: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Replace flagged samples by linear interpolation between their good neighbours, per column."""
    out = a_m_s2.copy()
    for j in range(a_m_s2.shape[1]):
        b = bad[:, j]
        if b.any() and (~b).sum() >= 2:
            out[b, j] = np.interp(t_s[b], t_s[~b], a_m_s2[~b, j])
    return out
