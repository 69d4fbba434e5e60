"""A torque about tank +Y that grows linearly with the time since the leak began."""

import numpy as np

from .base import Effect


def term(time_since_leak_s):
    """(time since leak onset, h) along tank +Y; 0 before the onset."""
    return np.maximum(time_since_leak_s, 0.0) / 3600.0 * np.array([0.0, 1.0, 0.0])


EFFECT = Effect("leak_torque_time_varying", "torque", "N m/h", 2.0e-5,
                "a torque about tank +Y that grows linearly with the time since the leak began", term,
                regressor_name="time since leak onset", per_sensor=False)
