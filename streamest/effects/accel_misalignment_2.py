"""A sensitive axis tilted toward the other perpendicular, s x p (accel_misalignment tilts toward p).

With accel_misalignment it spans every small rotation of the axis: s' = s + theta_1 p + theta_2 (s x p).
"""

import numpy as np

from .base import Effect
from .geometry import tilt_directions


def direction(directions: np.ndarray) -> np.ndarray:
    """s x p per sensor (M, 3), p = tilt_directions(s)."""
    S = np.asarray(directions, float)
    return np.cross(S, tilt_directions(S))


def term(force_along_m_s2):
    """The specific force along s x p, m/s^2."""
    return force_along_m_s2


EFFECT = Effect("accel_misalignment_2", "accel", "rad", 2.0e-3,
                "the sensitive axis tilted by a small angle toward s x p, the perpendicular accel_misalignment "
                "leaves (the two together: any small misalignment)",
                term, regressor_name="specific force across the sensitive axis, along s x p", direction=direction,
                default_sensor="Y1", plausible=0.05)  # the small-angle model: within 0.1 % up to 50 mrad
