"""A sensitive axis tilted by a small angle toward the spin-plane axis (geometry.tilt_directions)."""

from .base import Effect
from .geometry import tilt_directions


def term(force_along_m_s2):
    """The specific force along the tilt direction, m/s^2: s' = s + theta p reads s.f + theta p.f."""
    return force_along_m_s2


EFFECT = Effect("accel_misalignment", "accel", "rad", 2.0e-3,
                "the sensitive axis tilted by a small angle toward the spin-plane axis (see tilt_directions)",
                term, regressor_name="specific force across the sensitive axis", direction=tilt_directions,
                default_sensor="X3", plausible=0.05)  # the small-angle model: within 0.1 % up to 50 mrad
