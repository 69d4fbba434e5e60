"""Gyro scale-factor error: each gyro reads (1 + k) times its (tank-axis) rate."""

from .base import Effect


def term(rate_rad_s):
    """The rate about the gyro's axis, rad/s."""
    return rate_rad_s


EFFECT = Effect("gyro_scale", "gyro", "1", 1.0e-3,
                "gyro scale-factor error: each affected gyro reads (1 + k) times its rate", term,
                regressor_name="rate", plausible=0.1)  # 10 %: a gyro this far off is broken, not miscalibrated
