"""Extra effects, one module each: the simulator injects them, the estimators carry them, the
diagnosis proposes them (see base.py for what an effect declares, registry.py for how it is found).
"""

from .base import GYRO_AXES, STATE_SIGNALS, TELEMETRY_SIGNALS, Effect, EffectContext, SignalError
from .geometry import sensor_azimuth_rad, tilt_directions
from .registry import (REGISTRY, EffectSpec, apply, check_spec, get, listing, of_target, parse_spec, register,
                       sensor_mask)
from .registry import discover
from . import traced

discover()

__all__ = ["GYRO_AXES", "STATE_SIGNALS", "TELEMETRY_SIGNALS", "Effect", "EffectContext", "SignalError",
           "sensor_azimuth_rad", "tilt_directions", "REGISTRY", "EffectSpec", "apply",
           "check_spec", "get", "listing", "of_target", "parse_spec", "register", "sensor_mask", "traced"]
