"""Blind effects: simulator plug-ins the tracer has no entry for (tests and benchmarks only).

Each is an Effect outside the registry (streamest/effects/), injected through
EffectSpec(plugin=...) or a campaign's `plugins = "tests/blind_effects.py"`, and never named to
an estimator: the tracer (workflows/diagnosis/tracer.py) must find it from the signals. They vary
in mechanism (a lag the dictionary does not have, a rate, a product, a square, a random walk),
channel (four accelerometers, a gyro, the torque) and size; EXPECTED says, for scoring only, which
channel is right and which of the dictionary's families and operators name the mechanism.

Stateful terms (lags, the walk) keep their state between the simulator's chunks, which come in
time order; plugins() hands out fresh ones for each simulation.
"""

from __future__ import annotations

import inspect

import numpy as np

from streamest.effects import Effect


class _Lag:
    """A first-order lag of a (N, 1) signal with time constant tau_s, carried across chunks."""

    def __init__(self, signal: str, tau_s: float, centre: float = 0.0) -> None:
        self.signal, self.tau_s, self.centre = signal, tau_s, centre
        self.t, self.y = None, None
        self.__signature__ = inspect.Signature([inspect.Parameter(p, inspect.Parameter.KEYWORD_ONLY)
                                                for p in (signal, "time_s")])

    def __call__(self, **kw) -> np.ndarray:
        x, t = kw[self.signal][:, 0] - self.centre, kw["time_s"][:, 0]
        out = np.empty_like(x)
        y, tp = (x[0], t[0]) if self.y is None else (self.y, self.t)
        for i in range(len(x)):
            y += (1.0 - np.exp(-(t[i] - tp) / self.tau_s)) * (x[i] - y)
            tp = t[i]
            out[i] = y
        self.t, self.y = tp, y
        return out[:, None]


class _Walk:
    """A random walk of unit density (per sqrt(s)), carried across chunks; its own draw per simulation seed."""

    def __init__(self) -> None:
        self.rng = None
        self.t, self.y = None, 0.0

    def __call__(self, time_s, simulation_seed):
        if self.rng is None:
            self.rng = np.random.default_rng([20, int(simulation_seed)])
        t = time_s[:, 0]
        dt = np.diff(np.r_[t[0] if self.t is None else self.t, t])
        steps = self.rng.standard_normal(len(t)) * np.sqrt(np.maximum(dt, 0.0))
        w = self.y + np.cumsum(steps)
        self.t, self.y = float(t[-1]), float(w[-1])
        return w[:, None]


def plugins() -> dict[str, Effect]:
    """Fresh instances of the blind effects, by name."""
    fx = [
        Effect("blind_bias_box_lag400", "accel", "m/s^2/degC", 2e-5,
               "bias following the box temperature through a 400 s lag (a lag the dictionary lacks)",
               _Lag("box_temperature_degC", 400.0, 20.0), default_sensor="Z4"),
        Effect("blind_scale_temperature", "accel", "1/degC", 2e-4,
               "scale factor drifting with the sensor's own temperature",
               lambda reading_m_s2, accel_temperature_degC, accel_reference_temperature_degC:
               reading_m_s2 * (accel_temperature_degC - accel_reference_temperature_degC), default_sensor="X3"),
        Effect("blind_bias_spin_sq", "accel", "m/s^2/(rad/s)^2", 2e-5,
               "bias growing with the spin squared (a proof mass's centrifugal load)",
               lambda rate_rad_s: np.sum(rate_rad_s ** 2, axis=1, keepdims=True), default_sensor="Y1"),
        Effect("blind_gyro_box_lag1000", "gyro", "rad/s/degC", 2e-6,
               "gyro bias following the box temperature through a 1000 s lag",
               _Lag("box_temperature_degC", 1000.0, 20.0), default_sensor="GX"),
        Effect("blind_torque_box_temperature", "torque", "N m/degC", 3e-5,
               "a torque about the spin axis with the box temperature (uneven thermal emission)",
               lambda box_temperature_degC: (box_temperature_degC - 20.0) * np.array([[0.0, 1.0, 0.0]]),
               per_sensor=False),
        Effect("blind_bias_walk", "accel", "m/s^2/sqrt(s)", 3e-8,
               "a bias random walk (no regressor explains it)", _Walk(), default_sensor="X5"),
    ]
    return {e.name: e for e in fx}


# For scoring only: the right channel and the dictionary families / operators that name the mechanism.
EXPECTED: dict[str, dict] = {
    "blind_bias_box_lag400": {"channel": "Z4", "family": {"box_temperature"}, "operator": {"lag", "rate"}},
    "blind_scale_temperature": {"channel": "X3", "family": {"reading"}, "operator": {"product"},
                                "signal": {"reading_x_temperature"}},
    "blind_bias_spin_sq": {"channel": "Y1", "family": {"rate"}, "operator": {"square"}},
    "blind_gyro_box_lag1000": {"channel": "GX", "family": {"box_temperature"}, "operator": {"value", "lag"}},
    "blind_torque_box_temperature": {"channel": "torque", "family": {"box_temperature"}, "operator": {"value", "lag"}},
    "blind_bias_walk": {"channel": "X5", "mechanism": "random_walk"},
}
