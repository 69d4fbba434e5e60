"""The 64-sample Hamming smoothing of near-stationary data (the paper: 64/30 s window)."""

from __future__ import annotations

import numpy as np

WINDOW_SAMPLES = 64


def hamming(a: np.ndarray, window: int = WINDOW_SAMPLES) -> np.ndarray:
    """Normalised Hamming-window moving average along axis 0 (zero phase; edges use the data there)."""
    w = np.hamming(window)
    w /= w.sum()
    pad = window // 2
    padded = np.pad(a, ((pad, window - 1 - pad), (0, 0)), mode="edge")
    return np.column_stack([np.convolve(padded[:, j], w, mode="valid") for j in range(a.shape[1])])
