"""The housekeeping channels: one table, from which every stage knows them.

A channel is what the 3 Hz housekeeping telemeters beside the MSS frames. From this table: the
recording's Housekeeping message (telemetry/schema.py), the per-sample view and the live link's
codec (telemetry/frames.py, telemetry/mavlink/codec.py; the dialect's field of the same name in
mss.xml), the housekeeping rows and their causal rates and lags (preprocess/housekeeping.py,
hk_dynamics.py), the telemetry context's signals (preprocess/context.py, effects.TELEMETRY_SIGNALS),
the batch intervals' means, and the residual tracer's dictionary (effects/traced.py: a scalar
channel's value, rate and lags). A new channel is one entry here, its field in mss.xml, and the
simulator's model of it.

`optional`: added after the first recordings; a recording without it reads it as nan.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Channel:
    """One housekeeping channel: name (ending in its unit), width (1, or "M": one per accelerometer), unit,
    what it measures, the value before any sample has arrived, and for the tracer its family and meaning."""

    name: str
    width: int | str
    unit: str
    doc: str
    default: float
    family: str
    meaning: str
    optional: bool = False


CHANNELS: tuple[Channel, ...] = (
    # (the defaults nan: the body's reference temperatures and nominal bus voltage, preprocess/housekeeping.py)
    Channel("accel_temperature_degC", "M", "degC", "accelerometer temperatures T, degC",
            float("nan"), "accel_temperature", "its own temperature"),
    Channel("box_temperature_degC", 1, "degC", "MSS electronics-box temperature T_b, degC", 20.0, "box_temperature",
            "the box temperature"),
    Channel("hpt_bar", 1, "bar", "high-pressure transducer, bar", 0.0, "hpt", "the high-pressure tank pressure"),
    Channel("bus_voltage_V", 1, "V", "bus voltage, V", float("nan"), "bus_voltage", "the bus voltage"),
    Channel("gyro_temperature_degC", 1, "degC", "gyro block temperature, degC", 20.0, "gyro_temperature",
            "the gyros' temperature", optional=True),
)
SCALAR: tuple[str, ...] = tuple(c.name for c in CHANNELS if c.width == 1)


def get(name: str) -> Channel:
    """A channel by name."""
    for c in CHANNELS:
        if c.name == name:
            return c
    raise KeyError(f"no housekeeping channel {name!r}; known: {', '.join(c.name for c in CHANNELS)}")
