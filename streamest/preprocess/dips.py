"""Bus-voltage dips: found in the housekeeping voltage, and the accelerometer shift removed.

The paper shifts the signal over each dip by the difference of the averages on either side of
its edges. One dip gives that shift with the noise of ~10 s of data (8e-6 m/s^2), as large as
the errors the calibration is after, so the per-dip shifts are pooled: for each accelerometer,
shift = k * (voltage deficit), with k fitted to all the dips' edge differences, and the deficit's
own shape (interpolated to the frames) carries the correction across the edges.

Sign, the same in every output (the world file's dip_shift_m_s2_per_V, the EKF's bus_voltage_dip
term, the batch report's dip_shift_m_s2_per_V; docs/ICD.md): k > 0 means the reading drops by k
per volt of deficit, reading = true - k * (28 V - V) during a dip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, median_filter

from ..telemetry.frames import Series

DIP_THRESHOLD_V = 0.3  # a drop below the running baseline larger than this is a dip
BASELINE_S = 120.0
EDGE_S = 2.0  # averages on either side of an edge use this much data


@dataclass
class DipSummary:
    """What the dip correction found and did."""

    dips: int
    samples_shifted: int
    shift_m_s2_per_V: np.ndarray  # (M,) the reading's drop per volt of deficit (k > 0: it falls)
    shift_stderr_m_s2_per_V: np.ndarray  # (M,)


def voltage_deficit(housekeeping: Series) -> tuple[np.ndarray, np.ndarray]:
    """Housekeeping times (s) and how far the bus voltage is below its running baseline (V, >= 0)."""
    t = housekeeping.t_s
    v = housekeeping.bus_voltage_V.astype(float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    base = median_filter(v, size=max(3, int(BASELINE_S / dt) | 1), mode="nearest")
    # The baseline is a median, so with dips a third of the time it sits near the undipped level.
    deficit = np.maximum(base - v, 0.0)
    # Detect with a threshold, but keep the deficit's own values around each dip (its edges).
    on = deficit > DIP_THRESHOLD_V
    near = np.convolve(on.astype(float), np.ones(5), mode="same") > 0
    return t, np.where(near, deficit, 0.0)


def dip_spans(t_hk: np.ndarray, deficit: np.ndarray) -> list[tuple[float, float]]:
    """(start_s, end_s) of each run of housekeeping samples more than the threshold below the baseline."""
    on = deficit > DIP_THRESHOLD_V
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(on.astype(int)))
    starts = list(edges[~on[edges]] + 1) if len(edges) else []
    ends = list(edges[on[edges]] + 1) if len(edges) else []
    if on[0]:
        starts = [0] + starts
    if on[-1]:
        ends = ends + [len(on)]
    dt = float(np.median(np.diff(t_hk))) if len(t_hk) > 1 else 0.0
    return [(float(t_hk[a]), float(t_hk[b - 1] + dt)) for a, b in zip(starts, ends)]


def correct(a_m_s2: np.ndarray, t_s: np.ndarray, housekeeping: Series) -> tuple[np.ndarray, DipSummary]:
    """The accelerometer outputs with the dip shifts removed, and what was done."""
    m = a_m_s2.shape[1]
    none = DipSummary(0, 0, np.zeros(m), np.zeros(m))
    if len(housekeeping) < 3:
        return a_m_s2, none
    t_hk, deficit = voltage_deficit(housekeeping)
    spans = dip_spans(t_hk, deficit)
    if not spans:
        return a_m_s2, none
    d_frames = np.interp(t_s, t_hk, deficit)
    rows_x, rows_y = [], []
    # t_s is sorted: each window is a slice found by binary search.
    cuts = np.searchsorted(t_s, np.array([[s0 - EDGE_S - 0.5, s0 - 0.5, s0 + 0.5, s1 - 0.5, s1 + 0.5,
                                           s1 + EDGE_S + 0.5] for s0, s1 in spans]))
    steps = []
    for b0, b1, i0, i1, a0, a1 in cuts:
        if i1 - i0 < 3 or b1 - b0 < 3 or a1 - a0 < 3:
            continue
        mb, ma = a_m_s2[b0:b1].mean(0), a_m_s2[a0:a1].mean(0)
        rows_y.append(a_m_s2[i0:i1].mean(0) - 0.5 * (mb + ma))
        rows_x.append(d_frames[i0:i1].mean())
        steps.append(np.abs(ma - mb))
    if not rows_x:
        return a_m_s2, none
    x = np.asarray(rows_x)
    y = np.asarray(rows_y)
    # Dips during manoeuvres and slosh see the signal itself move; per accelerometer, the median of
    # the per-dip ratios over the dips whose two sides agree is robust to those.
    steps = np.asarray(steps)
    k = np.zeros(m)
    stderr = np.zeros(m)
    for j in range(m):
        calm = steps[:, j] <= np.median(steps[:, j]) * 3
        ratio = -y[calm, j] / x[calm]  # the drop per volt
        k[j] = np.median(ratio)
        stderr[j] = 1.2533 * 1.4826 * np.median(np.abs(ratio - k[j])) / np.sqrt(max(len(ratio), 1))
    corrected = a_m_s2 + np.outer(d_frames, k)
    return corrected, DipSummary(len(spans), int((d_frames > 0).sum()), k, stderr)


CAUSAL_BASELINE_S = 200.0  # longer than a revolution at the slowest plateau (0.05 rad/s: 126 s), a dip's third of it
CAUSAL_MEAN_S = 3.0  # the baseline is the highest 3 s mean, so the voltage noise hardly lifts it


def causal_deficit(t_s: np.ndarray, v_V: np.ndarray, history: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """How far the bus voltage is below its recent undipped level (V, >= 0), from past samples only.

    The streaming counterpart of voltage_deficit: the baseline is the highest CAUSAL_MEAN_S mean of
    the last CAUSAL_BASELINE_S, so the deficit is the dip alone, without the bus's slow drift (a
    regressor V - nominal would carry the drift into the accelerometer model). history is the
    (t_s, V) tail that the previous call returned; returns the deficit and the new tail.
    """
    t_s, v_V = np.asarray(t_s, float), np.asarray(v_V, float)
    th, vh = history if history is not None else (np.zeros(0), np.zeros(0))
    t = np.concatenate([th, t_s])
    v = np.concatenate([vh, v_V])
    if len(t) == 0:
        return np.zeros(0), (th, vh)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 3.0
    n_mean = max(1, int(round(CAUSAL_MEAN_S / dt)))
    n_base = max(n_mean, int(round(CAUSAL_BASELINE_S / dt)) | 1)
    c = np.cumsum(np.r_[0.0, v])
    i = np.arange(1, len(v) + 1)
    lo = np.maximum(i - n_mean, 0)
    mean = (c[i] - c[lo]) / (i - lo)  # trailing means
    # A trailing window [k - n_base + 1, k]: maximum_filter1d's origin shifts the window into the past.
    base = maximum_filter1d(mean, size=n_base, origin=n_base // 2, mode="nearest")
    deficit = np.maximum(base - v, 0.0)
    # The windows count samples, so the tail does too (by time it would come up short after a gap):
    # the next sample's baseline window and the trailing means in it.
    keep = slice(max(0, len(t) - (n_base + n_mean + 2)), None)
    return deficit[len(th):], (t[keep], v[keep])
