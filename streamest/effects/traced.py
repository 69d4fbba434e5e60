"""Traced terms: coefficient x a named signal, for effects nobody declared (the residual tracer's dictionary).

The registry (registry.py) holds the effects someone wrote a module for. The tracer
(workflows/diagnosis/tracer.py) looks further: it regresses each sensor's residual on every
signal of this dictionary, built from what the telemetry and the state carry, and a signal it
finds becomes a term of the model file under the name

    trace_<target>_<signal>        e.g. trace_accel_box_temperature_degC_lag300s

which `effects.get` turns into an Effect like any other: the EKF carries it as a linear term
(its signals come from telemetry: the housekeeping, its causal rates and lags, the measured
readings and rates), the batch path as an interval regressor, with no code per term.

Families (the mechanism a finding names; `reading` is the sensor's own specific force, M columns):

    housekeeping   value, causal rate, lags of each channel: accelerometer temperatures (own
                   sensor), box temperature, HPT, bus voltage
    reading        the reading, the reading x (T - T_ref) (a scale factor that follows temperature),
                   the reading x each sensor's reading, x each rate component
    rate           the rate components (tank axes, measured), their squares and products, |Omega|^2
    phase          cos and sin of the sun azimuth and of twice it (once and twice per revolution)
    time           hours since the first frame (drift)

Torque terms are the signal times the spin axis (tank axes): the torque loop tests the torque about it.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np

from .. import channels
from .base import Effect, check

PREFIX = "trace_"
# The housekeeping channels with one value per instant, and the lags the dictionary has (s): the
# causal signals preprocess/hk_dynamics.py computes for every stage.
SCALAR_CHANNELS: tuple[str, ...] = channels.SCALAR  # channels.py
LAGS_S: tuple[float, ...] = (60.0, 300.0, 1200.0)
TARGETS: tuple[str, ...] = ("accel", "gyro", "torque")
AXES = "xyz"


@dataclass(frozen=True)
class Signal:
    """One dictionary entry: a named signal expression, what it means, its family and operator."""

    name: str
    unit: str
    meaning: str  # how a finding reads: "<sensor>'s bias follows <meaning>"
    family: str  # the channel it comes from: accel_temperature, box_temperature, hpt, bus_voltage, reading, rate, phase, time
    operator: str  # value, rate, lag, product, square, harmonic, time
    targets: tuple[str, ...]
    fn: Callable[..., np.ndarray]  # of the context signals it names
    lag_s: float | None = None

    @property
    def needs(self) -> tuple[str, ...]:
        """The context signals it takes."""
        return tuple(inspect.signature(self.fn).parameters)


def _dyn(key: str) -> Callable:
    return lambda housekeeping_dynamics: housekeeping_dynamics[key]


def _channel(ch: str) -> Callable:
    """The housekeeping channel itself, as a function taking the signal of that name."""
    def fn(**kw):
        return kw[ch]

    fn.__signature__ = inspect.Signature([inspect.Parameter(ch, inspect.Parameter.KEYWORD_ONLY)])
    return fn


_FAMILY = {c.name: (c.family, c.unit, c.meaning) for c in channels.CHANNELS if c.width == 1}


def _dictionary() -> tuple[Signal, ...]:
    acc, all_ = ("accel",), TARGETS
    out = [Signal("accel_temperature_degC", "degC", "its own temperature", "accel_temperature", "value", acc,
                  lambda accel_temperature_degC: accel_temperature_degC),
           Signal("accel_temperature_rate", "degC/s", "its own temperature's rate of change", "accel_temperature",
                  "rate", acc, lambda accel_temperature_rate_degC_s: accel_temperature_rate_degC_s)]
    out += [Signal(f"accel_temperature_degC_lag{int(t)}s", "degC", f"its own temperature through a {t:.0f} s lag",
                   "accel_temperature", "lag", acc, _dyn(f"accel_temperature_degC_lag{int(t)}s"), t) for t in LAGS_S]
    for ch in SCALAR_CHANNELS:
        fam, unit, what = _FAMILY[ch]
        out.append(Signal(ch, unit, what, fam, "value", all_, _channel(ch)))
        out.append(Signal(f"{ch}_rate", f"{unit}/s", f"the rate of change of {what}", fam, "rate", all_,
                          _dyn(f"{ch}_rate")))
        out += [Signal(f"{ch}_lag{int(t)}s", unit, f"{what} through a {t:.0f} s lag", fam, "lag", all_,
                       _dyn(f"{ch}_lag{int(t)}s"), t) for t in LAGS_S]
    out += [Signal("reading", "m/s^2", "its own reading (a scale factor)", "reading", "value", acc,
                   lambda measured_reading_m_s2: measured_reading_m_s2),
            Signal("reading_x_temperature", "m/s^2 degC", "its reading times its temperature (a scale factor "
                   "that follows temperature)", "reading", "product", acc,
                   lambda measured_reading_m_s2, accel_temperature_degC, accel_reference_temperature_degC:
                   measured_reading_m_s2 * (accel_temperature_degC - accel_reference_temperature_degC))]
    out += [Signal(f"reading_x_rate_{a}", "m/s^2 rad/s", f"its reading times the rate about {a}", "reading",
                   "product", acc, (lambda i: lambda measured_reading_m_s2, measured_rate_rad_s:
                                    measured_reading_m_s2 * measured_rate_rad_s[:, i:i + 1])(i))
            for i, a in enumerate(AXES)]
    out += [Signal(f"rate_{a}", "rad/s", f"the rate about {a}", "rate", "value", all_,
                   (lambda i: lambda measured_rate_rad_s: measured_rate_rad_s[:, i:i + 1])(i))
            for i, a in enumerate(AXES)]
    for i in range(3):
        for j in range(i, 3):
            a, b = AXES[i], AXES[j]
            out.append(Signal(f"rate_{a}{b}", "(rad/s)^2", f"the rate product Omega_{a} Omega_{b}", "rate",
                              "square" if i == j else "product", all_,
                              (lambda i, j: lambda measured_rate_rad_s:
                               measured_rate_rad_s[:, i:i + 1] * measured_rate_rad_s[:, j:j + 1])(i, j)))
    out.append(Signal("spin_sq", "(rad/s)^2", "|Omega|^2 (a c.m. or a scale moving with the spin)", "rate", "square",
                      all_, lambda measured_rate_rad_s: np.sum(measured_rate_rad_s ** 2, axis=1, keepdims=True)))
    for k in (1, 2):
        for f, fn in (("cos", np.cos), ("sin", np.sin)):
            out.append(Signal(f"phase_{f}{k}", "1", f"{f}({k} x the sun azimuth): {'once' if k == 1 else 'twice'} "
                              "per revolution", "phase", "harmonic", ("accel", "gyro"),
                              (lambda fn, k: lambda sun_azimuth_rad: np.nan_to_num(fn(k * sun_azimuth_rad)))(fn, k)))
    out.append(Signal("time_h", "h", "the time (a drift)", "time", "time", all_, lambda time_s: time_s / 3600.0))
    return tuple(out)


def _products_with_sensors(names: tuple[str, ...]) -> tuple[Signal, ...]:
    """The reading times each sensor's reading (one signal per sensor of the array)."""
    return tuple(Signal(f"reading_x_{s}", "(m/s^2)^2", f"its reading times {s}'s", "reading", "product", ("accel",),
                        (lambda k: lambda measured_reading_m_s2:
                         measured_reading_m_s2 * measured_reading_m_s2[:, k:k + 1])(k))
                 for k, s in enumerate(names))


SIGNALS: tuple[Signal, ...] = _dictionary()
# The products with named sensors depend on the body's array: the Sloshsat's names, and any
# body's through `dictionary(target, names)`.
SLOSHSAT_ACCELS: tuple[str, ...] = ("Y1", "Z2", "X3", "Z4", "X5", "Y6")


def dictionary(target: str, accel_names: tuple[str, ...] = SLOSHSAT_ACCELS) -> tuple[Signal, ...]:
    """The signals a residual of this target is regressed on."""
    sig = SIGNALS + (_products_with_sensors(tuple(accel_names)) if target == "accel" else ())
    return tuple(s for s in sig if target in s.targets)


def name(target: str, signal: str) -> str:
    """The effect name of a traced term."""
    return f"{PREFIX}{target}_{signal}"


def is_traced(effect_name: str) -> bool:
    """Whether a name is a traced term's (trace_<target>_<signal>)."""
    return effect_name.startswith(PREFIX)


def parse(effect_name: str) -> tuple[str, Signal]:
    """(target, signal) of a traced term's name; ValueError naming the unknown part."""
    rest = effect_name[len(PREFIX):]
    target, _, sig = rest.partition("_")
    if target not in TARGETS:
        raise ValueError(f"traced term {effect_name!r}: unknown target {target!r}; known: {', '.join(TARGETS)}")
    known = dictionary(target)
    for s in known:
        if s.name == sig:
            return target, s
    raise ValueError(f"traced term {effect_name!r}: no {target} signal {sig!r}; known: "
                     f"{', '.join(s.name for s in known)}")


@lru_cache(maxsize=None)
def effect(effect_name: str) -> Effect:
    """The Effect of a traced term: its signal (times the spin axis for a torque), one coefficient per sensor."""
    target, s = parse(effect_name)
    params = list(s.needs) + (["spin_axis"] if target == "torque" else [])

    def term(**kw):
        v = s.fn(**{k: kw[k] for k in s.needs})
        return v * kw["spin_axis"][None, :] if target == "torque" else v

    term.__signature__ = inspect.Signature([inspect.Parameter(p, inspect.Parameter.KEYWORD_ONLY) for p in params])
    unit = {"accel": "m/s^2", "gyro": "rad/s", "torque": "N m"}[target]
    return check(Effect(effect_name, target, f"{unit} per {s.unit}", 0.0,
                  f"traced term: {target} {'about the spin axis ' if target == 'torque' else ''}following {s.meaning}",
                  term, regressor_name=s.name, plausible=np.inf))
