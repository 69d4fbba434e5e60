"""Candidate effects for the residual diagnosis, with regressors built from telemetry and the
estimated state, never from what was simulated.

Each candidate is a regressor per interval and accelerometer (J, M) that the batch path's joint
Eq. 20 fit can take as one more coefficient per accelerometer (interval_method.global_fit's
`extra`), or per interval and gyro axis (J, 3) for a gyro error (`extra_gyro`), and, where one exists, the registry effect (streamest/effects/) that has this regressor:
the name the EKF's model file and the simulator share. A candidate without a registry effect
can still be found; it is then reported as an effect the registry lacks.

The regressors are interval means, so they see effects that differ between intervals (with the
spin, the temperatures, the voltage, the time); an effect that averages out within an interval
(once per revolution) is not seen at this level.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ... import effects as fx
from ...config.body import Body
from ...interval_method import effect_regressors as er
from ...interval_method.database import IntervalData


@dataclass(frozen=True)
class Candidate:
    """One candidate effect: its name, regressor description, registry effect (or None), values (J, M)."""

    name: str
    regressor: str
    effect: str | None
    values: np.ndarray  # (J, M) for an accelerometer candidate, (J, 3) for a gyro one
    kind: str = "accel"


@dataclass(frozen=True)
class _Spec:
    name: str
    regressor: str
    effect: str | None
    build: Callable
    kind: str = "accel"


def _registry_specs() -> tuple[_Spec, ...]:
    """Every registered effect with an interval regressor is a candidate, under its own name."""
    return tuple(_Spec(e.name, e.regressor_name, e.name,
                       lambda db, sols, body, fit, name=e.name: er.regressor(name, db, sols, body, fit), e.target)
                 for e in fx.REGISTRY.values() if er.has_interval_regressor(e.name))


SPECS: tuple[_Spec, ...] = _registry_specs() + (
    _Spec("spin_squared", "|Omega|^2, (rad/s)^2", None,
          lambda db, sols, body, fit: np.repeat([[float(np.sum(iv.fit.mean_rate() ** 2))] for iv in db],
                                                body.n_accel, 1)),
    _Spec("time", "time since the first interval, h", None,
          lambda db, sols, body, fit: np.repeat([[(0.5 * (iv.t0_s + iv.t1_s) - db[0].t0_s) / 3600.0] for iv in db],
                                                body.n_accel, 1)),
    _Spec("spin_rate", "|Omega|, rad/s", None,
          lambda db, sols, body, fit: _common(db, body, lambda iv: float(np.linalg.norm(iv.fit.mean_rate())))),
    _Spec("box_temperature_rate", "dT_b/dt, degC/s", None,
          lambda db, sols, body, fit: _common(db, body, lambda iv: iv.box_temperature_rate_degC_s)),
    _Spec("hpt_rate", "dHPT/dt, bar/s", None, lambda db, sols, body, fit: _common(db, body, lambda iv: iv.hpt_rate_bar_s)),
    _Spec("bus_voltage_rate", "dV/dt, V/s", None,
          lambda db, sols, body, fit: _common(db, body, lambda iv: iv.bus_voltage_rate_V_s)),
    # The slosh and the liquid's c.m. settle after a firing: a residual decaying with the time since.
    _Spec("after_firing", "exp(-(time since the latest firing) / 600 s)", None,
          lambda db, sols, body, fit: _common(db, body, lambda iv: float(np.exp(-iv.since_firing_s / 600.0))
                                              if np.isfinite(iv.since_firing_s) else 0.0)),
    _Spec("box_temperature_squared", "(T_b - mean)^2, degC^2", None,
          lambda db, sols, body, fit: np.repeat(
              [[(iv.box_temperature_degC - np.mean([v.box_temperature_degC for v in db])) ** 2] for iv in db],
              body.n_accel, 1)),
)


def _common(db: list[IntervalData], body: Body, value: Callable) -> np.ndarray:
    """One value per interval, the same for every accelerometer (J, M)."""
    return np.repeat([[value(iv)] for iv in db], body.n_accel, 1)


def build(db: list[IntervalData], sols: list, body: Body, fit) -> dict[str, Candidate]:
    """Every candidate's regressor over the intervals (the state from the current fit)."""
    out = {}
    for sp in SPECS:
        v = np.asarray(sp.build(db, sols, body, fit), float)
        width = body.n_accel if sp.kind == "accel" else 3
        if v.shape == (len(db), width) and np.all(np.isfinite(v)) and np.ptp(v, axis=0).max() > 0:
            out[sp.name] = Candidate(sp.name, sp.regressor, sp.effect, v, sp.kind)
    return out
