"""A torque opposing the body rate, -c Omega: eddy-current or magnetic hysteresis damping of the spin.

It acts on the dynamics: the simulator's integrator and the EKF's process model evaluate the same
compiled term (effects/compiled.py), and the EKF carries c as a state (torque_terms).
"""

from .base import Effect


def term(rate_rad_s):
    """-Omega, rad/s (tank axes): the torque per unit coefficient."""
    return -rate_rad_s


EFFECT = Effect("torque_rate_damping", "torque", "N m s/rad", 2.0e-6,
                "a torque opposing the body rate, -c Omega (eddy-current or magnetic hysteresis damping)",
                term, regressor_name="-Omega", per_sensor=False)
