"""An accelerometer bias proportional to the rate of change of its temperature (thermal lag)."""

from .base import Effect


def term(accel_temperature_rate_degC_s):
    """dT/dt of each accelerometer, degC/s."""
    return accel_temperature_rate_degC_s


EFFECT = Effect("accel_thermal_lag", "accel", "m/s^2/(degC/s)", 2.0e-2,
                "accelerometer bias proportional to the rate of change of its temperature (thermal lag)",
                term, regressor_name="dT/dt")
