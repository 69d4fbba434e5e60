"""A first look at a pass from its telemetry alone: spin plateaus, events, sensor levels.

Uses only what a ground segment receives (no truth): the gyro rate magnitude, the events, the
housekeeping ranges and the accelerometer outputs converted with the nominal scale (Eq. 1 without
the temperature polynomials; the full conversion is preprocessing's job).
"""

from __future__ import annotations

import numpy as np

from ..config.body import Body
from ..telemetry.frames import Telemetry


def _block_means(x: np.ndarray, n: int) -> np.ndarray:
    m = len(x) // n
    return x[:m * n].reshape(m, n, *x.shape[1:]).mean(axis=1)


def spin_plateaus(t_s: np.ndarray, rate_rad_s: np.ndarray, *, block_s: float = 20.0, min_s: float = 300.0,
                  tolerance_rad_s: float = 3e-3) -> list[dict]:
    """Runs of near-constant gyro rate magnitude lasting at least `min_s`, from block means."""
    if len(t_s) < 2:
        return []
    fs = 1.0 / float(np.median(np.diff(t_s)))
    n = max(1, int(round(block_s * fs)))
    w = _block_means(np.linalg.norm(rate_rad_s, axis=1), n)
    tb = _block_means(t_s, n)
    out, i = [], 0
    while i < len(w):
        j = i + 1
        while j < len(w) and abs(w[j] - np.median(w[i:j])) < tolerance_rad_s and tb[j] - tb[j - 1] < 2 * block_s:
            j += 1
        if tb[j - 1] - tb[i] + block_s >= min_s:
            out.append({"start_s": round(max(float(tb[i] - block_s / 2), float(t_s[0])), 1), "end_s": round(float(tb[j - 1] + block_s / 2), 1),
                        "spin_rad_s": round(float(np.mean(w[i:j])), 5)})
        i = j
    return out


def summarise(tel: Telemetry, body: Body) -> dict:
    """Plateaus, event counts and sensor levels of a span of telemetry."""
    f, hk = tel.frames, tel.housekeeping
    t_s = f.t_s
    scale = body.stack("counts_to_m_s2")
    accel_m_s2 = f.accel_counts * scale
    ev_counts: dict[str, int] = {}
    for e in tel.events:
        ev_counts[e.kind] = ev_counts.get(e.kind, 0) + 1
    names = tel.accel_names
    sat_limit = body.stack("counts_limit")
    saturated = (np.abs(f.accel_counts) >= sat_limit).sum(axis=0)
    return {
        "plateaus": spin_plateaus(t_s, f.gyro_rad_s),
        "events": ev_counts,
        "thruster_firings": [{"t_s": round(e.t_s, 3), "pair": e.name, "duration_s": e.duration_s}
                             for e in tel.events if e.kind == "thruster"],
        "accel_mean_m_s2": dict(zip(names, np.round(accel_m_s2.mean(axis=0), 7).tolist())) if len(f) else {},
        "accel_std_m_s2": dict(zip(names, np.round(accel_m_s2.std(axis=0), 7).tolist())) if len(f) else {},
        "accel_saturated_samples": dict(zip(names, saturated.astype(int).tolist())) if len(f) else {},
        "hpt_bar": [round(float(hk.hpt_bar.min()), 2), round(float(hk.hpt_bar.max()), 2)] if len(hk) else None,
        "bus_voltage_V": [round(float(hk.bus_voltage_V.min()), 3), round(float(hk.bus_voltage_V.max()), 3)]
        if len(hk) else None,
        "box_temperature_degC": [round(float(hk.box_temperature_degC.min()), 2),
                                 round(float(hk.box_temperature_degC.max()), 2)] if len(hk) else None,
    }
