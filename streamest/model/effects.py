"""The registry of extra effects: each effect written once, for the simulator and the estimators.

Every effect is linear in its one parameter p: it changes its target by p * regressor, where the
regressor is built from quantities any stage has (telemetry, the predicted state):

    accel target: delta a_j   = p * x_j(t)     per accelerometer j, m/s^2
    gyro target:  delta w_i   = p * x_i(t)     per gyro axis i, rad/s
    torque target: delta tau  = p * x(t)       vector, N m

The simulator injects an effect with a value ("truth"); an estimator that declares it estimates p;
diagnosis proposes it from residuals. Adding an effect is one `register(Effect(...))` call here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np


class EffectContext:
    """Quantities an effect's regressor may use, evaluated on demand and cached.

    Arrays are over N instants; accelerometer quantities (N, M) in body order. Providers are
    callables so that a stage only computes what the active effects ask for.
    """

    def __init__(self, **providers: Callable[[], np.ndarray] | np.ndarray) -> None:
        self._providers = providers
        self._cache: dict[str, np.ndarray] = {}

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._cache:
            if name not in self._providers:
                raise AttributeError(f"effect context has no quantity {name!r}")
            p = self._providers[name]
            self._cache[name] = p() if callable(p) else p
        return self._cache[name]


@dataclass(frozen=True)
class Effect:
    """One extra effect: target, parameter unit and default, and its regressor."""

    name: str
    target: str  # "accel", "gyro" or "torque"
    unit: str
    default: float
    description: str
    regressor: Callable[[EffectContext], np.ndarray] = field(repr=False)
    per_sensor: bool = True  # may be applied to one sensor (NAME:SENSOR)
    default_sensor: str | None = None  # None: all sensors of the target
    regressor_name: str = ""
    # The same regressor as the EKF's measurement model computes it from the predicted state
    # (ekf/models.py): "reading_squared", "cross_axis_force" or "rate"; None when the regressor
    # comes from telemetry alone. tests/test_ekf_models.py checks that the two agree.
    state_regressor: str | None = None
    # The largest |value| the simulator takes without allow_extreme (same unit); None: 1000 times
    # the realistic default, the rule for effects whose model has no sharper validity bound.
    plausible: float | None = None

    @property
    def plausible_max(self) -> float:
        """The largest plausible |value|: beyond it a value is refused unless allow_extreme is given."""
        return self.plausible if self.plausible is not None else 1000.0 * abs(self.default)


REGISTRY: dict[str, Effect] = {}
GYRO_AXES: tuple[str, ...] = ("GX", "GY", "GZ")


def register(effect: Effect) -> Effect:
    """Add an effect to the registry (names are unique)."""
    if effect.name in REGISTRY:
        raise ValueError(f"effect {effect.name!r} registered twice")
    if effect.target not in ("accel", "gyro", "torque"):
        raise ValueError(f"effect {effect.name!r}: unknown target {effect.target!r}")
    REGISTRY[effect.name] = effect
    return effect


def get(name: str) -> Effect:
    """The effect of that name; unknown names raise ValueError listing the known ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown effect {name!r}; known effects: {', '.join(sorted(REGISTRY))}") from None


def tilt_directions(directions: np.ndarray) -> np.ndarray:
    """Unit vectors along which each sensitive axis tilts for `accel_misalignment`.

    X-like axes tilt toward +Z, Y- and Z-like axes toward +X (the spin-plane axes of a body
    spinning about Y, where a tilt is seen): p = normalised (e - (e.s) s).
    """
    out = np.empty_like(np.asarray(directions, float))
    for j, s in enumerate(np.asarray(directions, float)):
        e = np.array([0.0, 0.0, 1.0]) if np.argmax(np.abs(s)) == 0 else np.array([1.0, 0.0, 0.0])
        p = e - (e @ s) * s
        out[j] = p / np.linalg.norm(p)
    return out


register(Effect(
    "accel_bias_bus_voltage", "accel", "m/s^2/V", 2.0e-5,
    "accelerometer bias proportional to the bus voltage's departure from its nominal value",
    lambda c: np.broadcast_to((c.bus_voltage_V - c.bus_voltage_nominal_V)[:, None],
                              c.accel_temperature_degC.shape),
    regressor_name="bus_voltage_V - nominal"))

register(Effect(
    "accel_scale_quadratic", "accel", "1/(m/s^2)", 5.0e-4,
    "second-order scale factor K2: reading changes by K2 * a^2",
    lambda c: c.accel_nominal_m_s2 ** 2,
    regressor_name="a_p^2", state_regressor="reading_squared"))

register(Effect(
    "accel_thermal_lag", "accel", "m/s^2/(degC/s)", 2.0e-2,
    "accelerometer bias proportional to the rate of change of its temperature (thermal lag)",
    lambda c: c.accel_temperature_rate_degC_s,
    regressor_name="dT/dt"))

register(Effect(
    "accel_misalignment", "accel", "rad", 2.0e-3,
    "the sensitive axis tilted by a small angle toward the spin-plane axis (see tilt_directions)",
    lambda c: np.einsum("nmk,mk->nm", c.specific_force_m_s2, tilt_directions(c.directions)),
    default_sensor="X3", plausible=0.05,  # the small-angle model: within 0.1 % up to 50 mrad
    regressor_name="specific force across the sensitive axis", state_regressor="cross_axis_force"))

def sensor_azimuth_rad(positions_m: np.ndarray) -> np.ndarray:
    """Each sensor's azimuth about tank Y (M,), rad: atan2(x, z) of its position, the side of the box it is on."""
    r = np.asarray(positions_m, float)
    return np.arctan2(r[:, 0], r[:, 2])


def _sun_phase(c: EffectContext) -> np.ndarray:
    """The sun's azimuth less each sensor's (N, M), rad; nan where the azimuth is not known yet."""
    return np.asarray(c.sun_azimuth_rad, float)[:, None] - sensor_azimuth_rad(c.positions_m)[None, :]


# Once-per-revolution effects: the first harmonic of the sun's azimuth in the spin plane (the
# revolution phase, preprocess/revolution_phase.py), relative to the side of the box each sensor
# is on. A heating seen through a thermal lag has both parts. Where the phase is not known yet
# the regressor is 0: no information, rather than a wrong one.
register(Effect(
    "accel_sun_heating", "accel", "m/s^2", 5.0e-6,
    "a once-per-revolution bias, largest when the sun's azimuth in the spin plane is the sensor's "
    "(sun heating of its side of the box, not seen by its thermistor)",
    lambda c: np.nan_to_num(np.cos(_sun_phase(c)), nan=0.0),
    regressor_name="cos(sun azimuth - sensor azimuth)"))

register(Effect(
    "accel_sun_heating_lagged", "accel", "m/s^2", 5.0e-6,
    "a once-per-revolution bias in quadrature with accel_sun_heating: largest a quarter turn away "
    "from the sun facing the sensor's side (a heating seen through a thermal lag)",
    lambda c: np.nan_to_num(np.sin(_sun_phase(c)), nan=0.0),
    regressor_name="sin(sun azimuth - sensor azimuth)"))

register(Effect(
    "gyro_scale", "gyro", "1", 1.0e-3,
    "gyro scale-factor error: each affected gyro reads (1 + k) times its rate",
    lambda c: c.rate_rad_s, plausible=0.1,  # 10 %: a gyro this far off is broken, not miscalibrated
    regressor_name="rate", state_regressor="rate"))

register(Effect(
    "leak_torque_time_varying", "torque", "N m/h", 2.0e-5,
    "a torque about tank +Y that grows linearly with the time since the leak began",
    lambda c: np.outer(np.maximum(c.time_since_leak_s, 0.0) / 3600.0, [0.0, 1.0, 0.0]),
    per_sensor=False,
    regressor_name="time since leak onset"))


@dataclass(frozen=True)
class EffectSpec:
    """An effect switched on: name, which sensors (None: the effect's default), and value."""

    name: str
    value: float
    sensor: str | None = None

    @property
    def effect(self) -> Effect:
        """The registry entry."""
        return get(self.name)

    def to_dict(self) -> dict:
        """JSON-ready description, with unit and target."""
        e = self.effect
        return {"value": self.value, "sensor": self.sensor or e.default_sensor or "all",
                "unit": e.unit, "target": e.target, "description": e.description}


def check_spec(spec: EffectSpec, allow_extreme: bool = False) -> EffectSpec:
    """Refuse a NaN or infinite value, and one beyond the effect's plausible magnitude unless allow_extreme."""
    e = get(spec.name)
    where = f"effect {spec.name}" + (f":{spec.sensor}" if spec.sensor else "")
    if not math.isfinite(spec.value):
        raise ValueError(f"{where}={spec.value}: not a finite number")
    if abs(spec.value) > e.plausible_max and not allow_extreme:
        raise ValueError(f"{where}={spec.value:g} {e.unit}: beyond the plausible magnitude {e.plausible_max:g} "
                         f"(realistic {e.default:g}); pass --allow-extreme to simulate it anyway")
    return spec


def parse_spec(text: str, allow_extreme: bool = False) -> EffectSpec:
    """Parse NAME[:SENSOR][=VALUE]; a missing VALUE takes the effect's documented default."""
    name_part, _, value_part = text.partition("=")
    name, _, sensor = name_part.partition(":")
    name = name.strip()
    effect = get(name)
    if sensor and not effect.per_sensor:
        raise ValueError(f"effect {name!r} applies to the whole body; drop ':{sensor}'")
    if value_part.strip():
        try:
            value = float(value_part)
        except ValueError:
            raise ValueError(f"effect {name!r}: value {value_part!r} is not a number") from None
    else:
        value = effect.default
    return check_spec(EffectSpec(name, value, sensor.strip() or None), allow_extreme)


def sensor_mask(spec: EffectSpec, accel_names: list[str] | tuple[str, ...]) -> np.ndarray:
    """Boolean mask over the target's sensors (accelerometers or gyro axes) that spec affects."""
    e = spec.effect
    names = list(accel_names) if e.target == "accel" else list(GYRO_AXES)
    chosen = spec.sensor or e.default_sensor
    if e.target == "torque":
        return np.ones(3, bool)
    if chosen is None or chosen == "all":
        return np.ones(len(names), bool)
    if chosen not in names:
        raise ValueError(f"effect {spec.name!r}: unknown sensor {chosen!r}; "
                         f"{e.target} sensors are {', '.join(names)}")
    return np.array([n == chosen for n in names])


def apply(specs: list[EffectSpec], target: str, ctx: EffectContext,
          accel_names: list[str] | tuple[str, ...]) -> np.ndarray | None:
    """Sum of the changes the effects in `specs` make to `target`; None when none applies."""
    total = None
    for spec in specs:
        e = spec.effect
        if e.target != target:
            continue
        delta = spec.value * np.asarray(e.regressor(ctx), float)
        if target != "torque":
            delta = delta * sensor_mask(spec, accel_names)
        total = delta if total is None else total + delta
    return total


def listing() -> list[dict]:
    """Name, target, unit, default and description of every registered effect."""
    return [{"name": e.name, "target": e.target, "unit": e.unit, "default": e.default,
             "default_sensor": e.default_sensor or ("all" if e.per_sensor else "body"),
             "description": e.description, "regressor": e.regressor_name, "plausible_max": e.plausible_max}
            for e in sorted(REGISTRY.values(), key=lambda e: e.name)]
