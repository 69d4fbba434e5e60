"""A once-per-revolution bias: sun heating of the sensor's side of the box, not seen by its thermistor.

The first harmonic of the sun's azimuth in the spin plane (preprocess/revolution_phase.py)
relative to the side of the box each sensor is on. Where the phase is not known yet the
regressor is 0: no information, rather than a wrong one.
"""

import numpy as np

from .base import Effect


def term(sun_azimuth_rad, sensor_azimuth_rad):
    """cos(sun azimuth - sensor azimuth)."""
    return np.nan_to_num(np.cos(sun_azimuth_rad - sensor_azimuth_rad), nan=0.0)


EFFECT = Effect("accel_sun_heating", "accel", "m/s^2", 5.0e-6,
                "a once-per-revolution bias, largest when the sun's azimuth in the spin plane is the sensor's "
                "(sun heating of its side of the box, not seen by its thermistor)",
                term, regressor_name="cos(sun azimuth - sensor azimuth)")
