"""The second-order scale factor K2 (Eq. 1's SF beyond first order): the reading changes by K2 a^2."""

from .base import Effect


def term(reading_m_s2):
    """a_p^2, (m/s^2)^2: the square of Eq. 16's reading."""
    return reading_m_s2 ** 2


EFFECT = Effect("accel_scale_quadratic", "accel", "1/(m/s^2)", 5.0e-4,
                "second-order scale factor K2: reading changes by K2 * a^2", term, regressor_name="a_p^2")
