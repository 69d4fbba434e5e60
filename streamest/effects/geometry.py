"""Directions and angles that effects' terms use, from the MSS geometry alone."""

from __future__ import annotations

import numpy as np


def tilt_directions(directions: np.ndarray) -> np.ndarray:
    """Unit vectors (M, 3) along which each sensitive axis tilts for accel_misalignment.

    X-like axes tilt toward +Z, Y- and Z-like axes toward +X (the spin-plane axes of a body
    spinning about Y, where a tilt is seen): p = normalised (e - (e.s) s).
    """
    out = np.empty_like(np.asarray(directions, float))
    for j, s in enumerate(np.asarray(directions, float)):
        e = np.array([0.0, 0.0, 1.0]) if np.argmax(np.abs(s)) == 0 else np.array([1.0, 0.0, 0.0])
        p = e - (e @ s) * s
        out[j] = p / np.linalg.norm(p)
    return out


def sensor_azimuth_rad(positions_m: np.ndarray) -> np.ndarray:
    """Each sensor's azimuth about tank Y (M,), rad: atan2(x, z) of its position, the side of the box it is on."""
    r = np.asarray(positions_m, float)
    return np.arctan2(r[:, 0], r[:, 2])
