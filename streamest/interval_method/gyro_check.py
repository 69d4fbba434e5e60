"""Gyro check by revolution counting (the paper's "Gyroscope Errors" section).

The bus voltage dips once per revolution (the -Z side facing the sun). Over a long quiet span,
the dip times give the revolution period independently of the gyros: the mean rate 2 pi N / T,
and the time deficit of the gyro's prediction, T - N 2 pi / |Omega_gyro|, over the whole span
and over its halves.
"""

from __future__ import annotations

import numpy as np

from ..preprocess.dips import dip_spans, voltage_deficit
from ..telemetry.frames import Series


def revolutions(housekeeping: Series, t0_s: float, t1_s: float) -> np.ndarray:
    """Centre times of the voltage dips in [t0_s, t1_s), s."""
    hk = housekeeping.between(int(t0_s * 1e9), int(t1_s * 1e9))
    if len(hk) < 10:
        return np.zeros(0)
    t, deficit = voltage_deficit(hk)
    spans = dip_spans(t, deficit)
    # Drop dips touching the span's ends (cut off) and valve dips (short).
    c = [(a + b) / 2 for a, b in spans if a > t[0] and b < t[-1]]
    return np.asarray(c)


def check(housekeeping: Series, t0_s: float, t1_s: float, t_grid_s: np.ndarray, gyro_rate_rad_s: np.ndarray
          ) -> dict | None:
    """Revolutions counted from the dips against the gyro rate magnitude |Omega|(t) given on a grid."""
    c = revolutions(housekeeping, t0_s, t1_s)
    if len(c) < 6:
        return None
    periods = np.diff(c)
    med = np.median(periods)
    bad = np.flatnonzero(np.abs(periods - med) > 0.2 * med)  # a missed or split dip spoils the count
    if len(bad):
        c = c[: bad[0] + 1]
        if len(c) < 6:
            return None

    def gyro_angle(a: float, b: float) -> float:
        sel = (t_grid_s >= a) & (t_grid_s <= b)
        return float(np.trapezoid(gyro_rate_rad_s[sel], t_grid_s[sel]))

    def summary(i0: int, i1: int) -> dict:
        n = i1 - i0
        span = c[i1] - c[i0]
        angle = gyro_angle(c[i0], c[i1])
        w_mean = angle / span
        return {"revolutions": int(n), "duration_s": float(span), "rate_from_dips_rad_s": float(2 * np.pi * n / span),
                "gyro_rate_rad_s": float(w_mean), "time_deficit_s": float((2 * np.pi * n - angle) / w_mean)}

    n = len(c) - 1
    out = {"start_s": float(c[0]), "end_s": float(c[-1]), **summary(0, n)}
    if n >= 4:
        out["first_half"] = summary(0, n // 2)
        out["second_half"] = summary(n // 2, n)
    return out
