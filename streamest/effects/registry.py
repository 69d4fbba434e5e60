"""The registry: every module of streamest/effects/ that defines EFFECT, found at import.

Adding an effect is one new module here (and its test); the simulator, the EKF, the batch path and
the diagnosis find it through this registry. Also: effect specifications (NAME[:SENSOR][=VALUE]),
sensor masks and the sum of switched-on effects.
"""

from __future__ import annotations

import importlib
import math
import pkgutil
from pathlib import Path
from dataclasses import dataclass

import numpy as np

from . import traced
from .base import GYRO_AXES, Effect, EffectContext, check

REGISTRY: dict[str, Effect] = {}
_NOT_EFFECTS = {"base", "registry", "geometry", "codegen", "compiled", "traced"}


def register(effect: Effect) -> Effect:
    """Add an effect to the registry (names are unique, declarations checked)."""
    if effect.name in REGISTRY:
        raise ValueError(f"effect {effect.name!r} registered twice")
    REGISTRY[effect.name] = check(effect)
    return effect


def discover() -> None:
    """Register every effect module of the package (each declares EFFECT), once, at import."""
    package = __name__.rsplit(".", 1)[0]  # streamest.effects, this module's package
    for info in sorted(pkgutil.iter_modules([str(Path(__file__).parent)]), key=lambda i: i.name):
        if info.name in _NOT_EFFECTS:
            continue
        mod = importlib.import_module(f"{package}.{info.name}")
        effect = getattr(mod, "EFFECT", None)
        if not isinstance(effect, Effect):
            raise ValueError(f"streamest/effects/{info.name}.py defines no EFFECT = Effect(...)")
        if effect.name != info.name:
            raise ValueError(f"streamest/effects/{info.name}.py: its effect is named {effect.name!r}; "
                             "the module and the effect share one name")
        register(effect)


def get(name: str) -> Effect:
    """The effect of that name (a registry effect, or a traced term: effects/traced.py); unknown
    names raise ValueError listing the known ones."""
    if traced.is_traced(name):
        return traced.effect(name)
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown effect {name!r}; known effects: {', '.join(sorted(REGISTRY))}") from None


def of_target(target: str, state_dependent: bool | None = None) -> list[Effect]:
    """The registered effects of a target (by name), optionally only the state-dependent or the telemetry ones."""
    return [e for _, e in sorted(REGISTRY.items())
            if e.target == target and (state_dependent is None or e.state_dependent == state_dependent)]


@dataclass(frozen=True)
class EffectSpec:
    """An effect switched on: name, which sensors (None: the effect's default), and value."""

    name: str
    value: float
    sensor: str | None = None
    plugin: Effect | None = None  # an effect outside the registry (a test's blind effect), simulated only

    @property
    def effect(self) -> Effect:
        """The registry entry (or the plugin)."""
        return self.plugin if self.plugin is not None else get(self.name)

    def to_dict(self) -> dict:
        """JSON-ready description, with unit and target."""
        e = self.effect
        return {"value": self.value, "sensor": self.sensor or e.default_sensor or "all",
                "unit": e.unit, "target": e.target, "description": e.description}


def check_spec(spec: EffectSpec, allow_extreme: bool = False) -> EffectSpec:
    """Refuse a NaN or infinite value, and one beyond the effect's plausible magnitude unless allow_extreme."""
    e = spec.effect
    where = f"effect {spec.name}" + (f":{spec.sensor}" if spec.sensor else "")
    if not math.isfinite(spec.value):
        raise ValueError(f"{where}={spec.value}: not a finite number")
    if abs(spec.value) > e.plausible_max and not allow_extreme:
        raise ValueError(f"{where}={spec.value:g} {e.unit}: beyond the plausible magnitude {e.plausible_max:g} "
                         f"(realistic {e.default:g}); pass --allow-extreme to simulate it anyway")
    return spec


def parse_spec(text: str, allow_extreme: bool = False, plugins: dict[str, Effect] | None = None) -> EffectSpec:
    """Parse NAME[:SENSOR][=VALUE]; a missing VALUE takes the effect's documented default. NAME may
    be one of `plugins` (effects outside the registry, for the simulator only)."""
    name_part, _, value_part = text.partition("=")
    name, _, sensor = name_part.partition(":")
    name = name.strip()
    plugin = (plugins or {}).get(name)
    effect = plugin if plugin is not None else get(name)
    if sensor and not effect.per_sensor:
        raise ValueError(f"effect {name!r} applies to the whole body; drop ':{sensor}'")
    if value_part.strip():
        try:
            value = float(value_part)
        except ValueError:
            raise ValueError(f"effect {name!r}: value {value_part!r} is not a number") from None
    else:
        value = effect.default
    return check_spec(EffectSpec(name, value, sensor.strip() or None, plugin), allow_extreme)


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


def apply(specs: list[EffectSpec], target: str, ctx: EffectContext, accel_names: list[str] | tuple[str, ...],
          shape: tuple[int, int], directions: np.ndarray | None = None, specific_force=None) -> np.ndarray | None:
    """Sum of the changes (N, M) or (N, 3) the effects in `specs` make to `target`; None when none applies."""
    total = None
    for spec in specs:
        e = spec.effect
        if e.target != target:
            continue
        delta = spec.value * np.broadcast_to(e.regressor(ctx, directions, specific_force), shape)
        if target != "torque":
            delta = delta * sensor_mask(spec, accel_names)
        total = delta if total is None else total + delta
    return total


def listing() -> list[dict]:
    """Name, target, unit, default, signals and description of every registered effect."""
    return [{"name": e.name, "target": e.target, "unit": e.unit, "default": e.default,
             "default_sensor": e.default_sensor or ("all" if e.per_sensor else "body"),
             "description": e.description, "regressor": e.regressor_name, "plausible_max": e.plausible_max,
             "signals": list(e.signals), "state_dependent": e.state_dependent}
            for e in sorted(REGISTRY.values(), key=lambda e: e.name)]
