"""What an effect is: one measurement (or torque) term, linear in its one parameter, written once.

An effect changes its target by p * g(signals), where g is its `term`, a function of named
signals that every stage can supply:

    accel target:  delta a_j  = p * g_j     per accelerometer j, m/s^2      (g: (N, M))
    gyro target:   delta w_i  = p * g_i     per gyro axis i, rad/s          (g: (N, 3))
    torque target: delta tau  = p * g       vector, N m, tank axes          (g: (N, 3))

The simulator evaluates g on the truth, the batch path on interval means, the EKF on the
telemetry or, for the signals of STATE_SIGNALS, on its predicted state; the EKF's value and
gradient of a state-dependent term are generated from the same function by sympy
(streamest/effects/codegen.py writes effects/compiled.py). So a term that uses a state signal
must be sympy-compatible: arithmetic and powers of its signals, nothing numpy-only.

Signals (arrays over N instants; per-instant scalars are (N, 1) columns so that they broadcast
against per-sensor arrays):
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..channels import CHANNELS

GYRO_AXES: tuple[str, ...] = ("GX", "GY", "GZ")

# Signals the EKF computes from its predicted state (with their gradients): name -> meaning.
STATE_SIGNALS: dict[str, str] = {
    "reading_m_s2": "Eq. 16's reading along each sensor's sensitive axis (no Eq. 20 errors), (N, M)",
    "force_along_m_s2": "Eq. 16's specific force along the effect's own `direction` per sensor, (N, M)",
    "rate_rad_s": "the body rate, tank axes, (N, 3); a gyro term returns (N, 3), one column per gyro axis",
}
# Signals from telemetry and geometry alone (known before an update): every housekeeping channel
# (channels.py) under its name, and what the stages derive.
TELEMETRY_SIGNALS: dict[str, str] = {
    **{c.name: f"{c.doc}, (N, {'M' if c.width == 'M' else 1})" for c in CHANNELS},
    "accel_temperature_rate_degC_s": "its rate of change, causal in the EKF, (N, M)",
    "bus_voltage_nominal_V": "the body's nominal bus voltage (Body.bus_nominal_V), scalar",
    "sun_azimuth_rad": "the sun's azimuth in the spin plane (preprocess/revolution_phase.py), nan where unknown, (N, 1)",
    "sensor_azimuth_rad": "each sensor's azimuth about tank Y, atan2(x, z) of its position, (M,)",
    "time_since_leak_s": "time since the leak began, (N, 1)",
    # for the traced terms (effects/traced.py):
    "housekeeping_dynamics": "the housekeeping channels' causal rates and lags (preprocess/hk_dynamics.py), name -> (N, 1) or (N, M)",
    "time_s": "the time, s, (N, 1)",
    "measured_reading_m_s2": "Eq. 16's steady reading at the measured rate and the predicted c.m. (batch: the joint fit's), (N, M)",
    "measured_rate_rad_s": "the measured rate, tank axes, (N, 3)",
    "accel_reference_temperature_degC": "each accelerometer's reference temperature T_ref, (M,)",
    "spin_axis": "the prior major principal axis, tank axes, (3,)",
}
# Signals only the simulator has (the truth), for effects outside the registry (tests' blind effects).
SIMULATOR_SIGNALS: dict[str, str] = {
    "hpt_rate_bar_s": "the true HPT's rate of change, bar/s, (N, 1)",
    "simulation_seed": "the simulation's seed (a stochastic plug-in draws its own realisation from it)",
}
__doc__ += "".join(f"\n    {k:31s} {v}" for k, v in {**STATE_SIGNALS, **TELEMETRY_SIGNALS}.items()) + "\n"


class EffectContext:
    """The signals of one stage, evaluated on demand and cached (providers are callables or arrays)."""

    def __init__(self, **providers: Callable[[], np.ndarray] | np.ndarray | float) -> None:
        self._providers = providers
        self._cache: dict[str, np.ndarray] = {}

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._cache:
            if name not in self._providers:
                raise AttributeError(f"effect context has no signal {name!r}")
            p = self._providers[name]
            self._cache[name] = p() if callable(p) else p
        return self._cache[name]

    def with_signals(self, **providers) -> "EffectContext":
        """A context with some signals added or replaced (an effect's own force_along_m_s2)."""
        out = EffectContext(**{**self._providers, **providers})
        out._cache = {k: v for k, v in self._cache.items() if k not in providers}
        return out


class SignalError(ValueError):
    """A stage cannot supply a signal an effect's term needs."""


@dataclass(frozen=True)
class Effect:
    """One extra effect: target, parameter unit and magnitude, and its term g(signals).

    `term` takes the signals it names as keyword arguments (`def term(reading_m_s2): ...`);
    `direction` (accelerometer effects that use force_along_m_s2) gives the unit direction per
    sensor, (M, 3), from the sensitive axes (M, 3).
    """

    name: str
    target: str  # "accel", "gyro" or "torque"
    unit: str
    default: float  # the realistic magnitude, in `unit`
    description: str
    term: Callable[..., np.ndarray] = field(repr=False)
    regressor_name: str = ""
    direction: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)
    per_sensor: bool = True  # may be applied to one sensor (NAME:SENSOR)
    default_sensor: str | None = None  # None: all sensors of the target
    # The largest |value| the simulator takes without allow_extreme (same unit); None: 1000 times
    # the realistic default, the rule for effects whose model has no sharper validity bound.
    plausible: float | None = None

    @property
    def signals(self) -> tuple[str, ...]:
        """The signals the term takes, in its signature's order."""
        return tuple(inspect.signature(self.term).parameters)

    @property
    def state_signals(self) -> tuple[str, ...]:
        """The signals of the term that the EKF computes from its state."""
        return tuple(s for s in self.signals if s in STATE_SIGNALS)

    @property
    def state_dependent(self) -> bool:
        """Whether the term depends on the state (the EKF carries its gradient)."""
        return bool(self.state_signals)

    @property
    def plausible_max(self) -> float:
        """The largest plausible |value|: beyond it a value is refused unless allow_extreme is given."""
        return self.plausible if self.plausible is not None else 1000.0 * abs(self.default)

    def regressor(self, ctx: EffectContext, directions: np.ndarray | None = None,
                  specific_force: Callable[[], np.ndarray] | None = None) -> np.ndarray:
        """g evaluated on a stage's signals; force_along_m_s2 from `specific_force` (N, M, 3) and the
        effect's direction where the stage gives the vector and not the projection."""
        if self.direction is not None and specific_force is not None:
            P = self.direction(np.asarray(directions, float))
            ctx = ctx.with_signals(force_along_m_s2=lambda: np.einsum("nmk,mk->nm", specific_force(), P))
        kwargs = {}
        for s in self.signals:
            try:
                kwargs[s] = getattr(ctx, s)
            except AttributeError:
                raise SignalError(f"effect {self.name!r} needs the signal {s!r}, which this stage does not supply") from None
        return np.asarray(self.term(**kwargs), float)


def check(effect: Effect) -> Effect:
    """Refuse an effect whose declaration the stages cannot carry (unknown target or signal)."""
    if effect.target not in ("accel", "gyro", "torque"):
        raise ValueError(f"effect {effect.name!r}: unknown target {effect.target!r}")
    unknown = [s for s in effect.signals if s not in STATE_SIGNALS and s not in TELEMETRY_SIGNALS]
    if unknown:
        raise ValueError(f"effect {effect.name!r}: unknown signal(s) {', '.join(unknown)}; "
                         f"known: {', '.join([*STATE_SIGNALS, *TELEMETRY_SIGNALS])}")
    if "force_along_m_s2" in effect.signals and effect.direction is None:
        raise ValueError(f"effect {effect.name!r}: force_along_m_s2 needs a direction")
    if effect.target == "accel" and "rate_rad_s" in effect.signals:
        raise ValueError(f"effect {effect.name!r}: an accelerometer term takes the rate through its readings")
    if effect.target != "accel" and {"reading_m_s2", "force_along_m_s2"} & set(effect.signals):
        raise ValueError(f"effect {effect.name!r}: a {effect.target} term cannot use accelerometer readings")
    if effect.state_dependent and len(effect.state_signals) < len(effect.signals):
        raise ValueError(f"effect {effect.name!r}: a term of state signals ({', '.join(effect.state_signals)}) "
                         "cannot also take telemetry signals (the generated EKF terms have no telemetry inputs)")
    return effect
