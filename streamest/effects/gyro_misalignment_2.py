"""Gyro misalignment, the other direction: each gyro axis tilted toward the previous tank axis (GX toward Z, ...)."""

from .base import Effect


def term(rate_rad_s):
    """The rate about the tank axis each gyro tilts toward, rad/s: (Omega_z, Omega_x, Omega_y)."""
    return rate_rad_s[:, [2, 0, 1]]


EFFECT = Effect("gyro_misalignment_2", "gyro", "rad", 2.0e-4,
                "each affected gyro's axis tilted by a small angle toward the previous tank axis (X->Z, Y->X, Z->Y); "
                "with gyro_misalignment, any small misalignment of the triad", term,
                regressor_name="rate about the previous tank axis", plausible=0.05)
