"""Gyro misalignment: each gyro axis tilted toward the next tank axis (GX toward Y, GY toward Z, GZ toward X)."""

from .base import Effect


def term(rate_rad_s):
    """The rate about the tank axis each gyro tilts toward, rad/s: (Omega_y, Omega_z, Omega_x)."""
    return rate_rad_s[:, [1, 2, 0]]


EFFECT = Effect("gyro_misalignment", "gyro", "rad", 2.0e-4,
                "each affected gyro's axis tilted by a small angle toward the next tank axis (X->Y, Y->Z, Z->X); "
                "with gyro_misalignment_2, any small misalignment of the triad", term,
                regressor_name="rate about the next tank axis", plausible=0.05)  # the small-angle model
