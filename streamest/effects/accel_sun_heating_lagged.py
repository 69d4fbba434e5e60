"""The sun heating's quadrature part: a heating seen through a thermal lag (see accel_sun_heating)."""

import numpy as np

from .base import Effect


def term(sun_azimuth_rad, sensor_azimuth_rad):
    """sin(sun azimuth - sensor azimuth)."""
    return np.nan_to_num(np.sin(sun_azimuth_rad - sensor_azimuth_rad), nan=0.0)


EFFECT = Effect("accel_sun_heating_lagged", "accel", "m/s^2", 5.0e-6,
                "a once-per-revolution bias in quadrature with accel_sun_heating: largest a quarter turn away "
                "from the sun facing the sensor's side (a heating seen through a thermal lag)",
                term, regressor_name="sin(sun azimuth - sensor azimuth)")
