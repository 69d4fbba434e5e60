"""Bus voltage: slow drift and noise, with dips once per revolution (the -Z side, which has no
solar array, facing the sun) and at pressure-valve activations."""

from __future__ import annotations

import numpy as np

from ..model.attitude import rotate_to_body
from .world import World


def _edge(x: np.ndarray, width: float) -> np.ndarray:
    """0 below -width/2, 1 above +width/2, smooth in between."""
    u = np.clip(x / width + 0.5, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def undipped_voltage(t_s: np.ndarray, world: World) -> np.ndarray:
    """Bus voltage without dips (N,), V: nominal plus slow drift."""
    p = world.power
    return p["nominal_V"] + p["drift_amplitude_V"] * np.sin(2 * np.pi * np.asarray(t_s, float) / p["drift_period_s"])


def dip_depth(t_s: np.ndarray, attitude_wxyz: np.ndarray, valve_times_s: list[float], world: World) -> np.ndarray:
    """How far the voltage is pulled down (N,), V, by the sun on -Z and by valve activations."""
    p = world.power
    sun_b = rotate_to_body(attitude_wxyz, world.sun_direction_inertial)
    cos_minus_z = -sun_b[:, 2]
    depth = p["sun_dip_V"] * _edge(cos_minus_z - p["sun_dip_cos"], p["sun_dip_edge"])
    t = np.asarray(t_s, float)
    for tv in valve_times_s:
        on = (t >= tv) & (t < tv + p["valve_dip_s"])
        depth[on] += p["valve_dip_V"]
    return depth
