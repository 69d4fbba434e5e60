"""Causal dynamics of the housekeeping channels: rates of change and first-order lags.

The residual tracer's dictionary (effects/traced.py) asks whether a sensor's residual follows a
housekeeping channel through a thermal or pneumatic lag, or its rate of change. These are the
signals it needs, computed from past samples only, so that the EKF (span by span, the state
carried between spans), the batch path and the tracer (the whole series at once) see the same
numbers:

    rate:  the trailing least-squares slope over rates.RATE_WINDOW_S (preprocess/rates.py, the
           dips' imprint fitted alongside), units per s
    lag:   y' = (x - y) / tau, integrated exactly between samples for a held input,
           y(first sample) = x(first sample); tau in LAGS_S

Columns (COLUMNS, for a body of M accelerometers: the accelerometer temperatures' lags are M
columns each, the others one):
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..effects.traced import LAGS_S, SCALAR_CHANNELS
from . import rates

__all__ = ["LAGS_S", "SCALAR_CHANNELS", "HkDynamics", "columns", "split", "width"]
# Separated by more than this, two samples start the lag afresh (a gap: the channel's past is unknown).
RESTART_S = 600.0


def columns(m: int) -> list[tuple[str, int]]:
    """(name, width) of each group of columns, in order: scalar rates, scalar lags, accelerometer-temperature lags."""
    out = [(f"{c}_rate", 1) for c in SCALAR_CHANNELS]
    out += [(f"{c}_lag{int(tau)}s", 1) for c in SCALAR_CHANNELS for tau in LAGS_S]
    out += [(f"accel_temperature_degC_lag{int(tau)}s", m) for tau in LAGS_S]
    return out


__doc__ += "\n".join(f"    {n}" for n, _w in columns(1)) + "\n"


def width(m: int) -> int:
    """Number of columns for M accelerometers."""
    return sum(w for _n, w in columns(m))


def split(values: np.ndarray, m: int) -> dict[str, np.ndarray]:
    """Columns (N, width(m)) as name -> (N, 1) or (N, M)."""
    out, i = {}, 0
    for name, w in columns(m):
        out[name] = values[:, i:i + w]
        i += w
    return out


@dataclass
class HkDynamics:
    """The state the dynamics carry from one batch of housekeeping samples to the next."""

    slope_history: tuple | None = None
    lag_t_s: float = np.nan
    lag_y: np.ndarray | None = None  # (len(LAGS_S), channels) the lags' outputs at lag_t_s

    def step(self, t_s: np.ndarray, channels: dict[str, np.ndarray], deficit_V: np.ndarray,
             commit: bool = True) -> np.ndarray:
        """The columns (N, width(M)) at these samples, from these and the past ones, of the channels
        by name (every scalar channel and accel_temperature_degC: a Housekeeping series' columns);
        commit=False leaves the carried state as it was (a look-ahead sample, computed as the next call will)."""
        t_s = np.asarray(t_s, float)
        missing = np.full(len(t_s), np.nan)  # a channel added later that the producer does not give
        scal = np.column_stack([channels.get(c, missing) for c in SCALAR_CHANNELS]).astype(float)
        X = np.column_stack([scal, np.asarray(channels["accel_temperature_degC"], float)])
        S = len(SCALAR_CHANNELS)
        if len(t_s) == 0:
            return np.zeros((0, width(X.shape[1] - S)))
        slope, hist = rates.causal_slope(t_s, scal, deficit_V, self.slope_history)
        lags, t_last, y_last = _lags(t_s, X, self.lag_t_s, self.lag_y)
        if commit:
            self.slope_history, self.lag_t_s, self.lag_y = hist, t_last, y_last
        k = len(LAGS_S)
        out = [slope] + [lags[j][:, c:c + 1] for c in range(S) for j in range(k)] + [lags[j][:, S:] for j in range(k)]
        return np.column_stack(out)


def _lags(t_s: np.ndarray, X: np.ndarray, t_prev: float, y_prev: np.ndarray | None):
    """First-order lags of X (N, C) at each LAGS_S; the last time and outputs to carry on from."""
    n = len(t_s)
    out = [np.empty_like(X) for _ in LAGS_S]
    y = None if y_prev is None else y_prev.copy()
    tp = t_prev
    for i in range(n):
        if y is None or not np.isfinite(tp) or t_s[i] - tp > RESTART_S or t_s[i] < tp:
            y = np.repeat(X[i][None], len(LAGS_S), 0)
        else:
            dt = t_s[i] - tp
            for j, tau in enumerate(LAGS_S):
                y[j] += (1.0 - np.exp(-dt / tau)) * (X[i] - y[j])
        for j in range(len(LAGS_S)):
            out[j][i] = y[j]
        tp = t_s[i]
    return out, tp, y
