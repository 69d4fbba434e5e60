"""An accelerometer bias proportional to the bus voltage's departure from its nominal value."""

from .base import Effect


def term(bus_voltage_V, bus_voltage_nominal_V):
    """V - V_nominal, V."""
    return bus_voltage_V - bus_voltage_nominal_V


EFFECT = Effect("accel_bias_bus_voltage", "accel", "m/s^2/V", 2.0e-5,
                "accelerometer bias proportional to the bus voltage's departure from its nominal value",
                term, regressor_name="bus_voltage_V - nominal")
