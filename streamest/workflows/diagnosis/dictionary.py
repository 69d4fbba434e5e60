"""The one dictionary of candidate signals every evidence path draws from.

Three kinds of entry, one list (entries()):

    effect   a registry effect (streamest/effects/): a module someone wrote, which the simulator
             injects, the EKF carries in its state and the batch fit as a regressor
    signal   a traced signal (effects/traced.py): coefficient x a named signal of the telemetry
             context or the state, carried as a traced term (trace_<target>_<signal>)
    lead     a regressor no estimator carries (|Omega|^2 on interval means, the time since a
             firing, ...): found, it is reported as an indication for a new effect

Each entry says what it multiplies and, where it has them, its interval regressor (the batch
intervals' joint Eq. 20 fit, per accelerometer or gyro axis) and its torque regressor (the
spin-axis torque per interval). The paths take their candidates from here: the batch intervals
(effects and leads with an interval regressor), the torque law (torque effects, leads and
signals), the EKF's state (effects the filter can carry), the tracer's interval and innovation
paths (signals). Every candidate's regressor and its EKF term come from one definition: the
effect's term, or the traced signal's.

The regressors are built from telemetry and the estimated state, never from what was simulated.
Interval means see effects that differ between intervals (with the spin, the temperatures, the
voltage, the time); an effect that averages out within an interval (once per revolution) is seen
by the innovation paths only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np

from ... import effects as fx
from ...config.body import Body
from ...interval_method import effect_regressors as er
from ...interval_method.database import IntervalData
from ...interval_method.effect_regressors import interval_context, torque_column
from ...interval_method.spin_torque import SpinTorques

# The tracer's interval paths see the slow families (the EKF's random walks follow part of them):
# every family but the revolution phase, which an interval mean averages out.
INTERVAL_FAMILIES = ("accel_temperature", "box_temperature", "hpt", "bus_voltage", "time", "reading", "rate")


@dataclass(frozen=True)
class Entry:
    """One candidate: its name, kind (effect, signal, lead), target, what its coefficient multiplies,
    the model-file term it becomes (None: a lead), and its regressor builders where it has them."""

    name: str
    kind: str
    target: str
    regressor: str
    term: str | None
    interval: Callable[[list, list, Body, object], np.ndarray] | None = None  # (db, sols, body, fit) -> (J, M | 3)
    torque: Callable[[list, SpinTorques, float], np.ndarray] | None = None  # (db, spin torques, leak onset) -> (J,)
    signal: object = None  # a traced signal's description (effects/traced.Signal: family, operator, meaning)


def _common(db: list[IntervalData], body: Body, value: Callable) -> np.ndarray:
    """One value per interval, the same for every accelerometer (J, M)."""
    return np.repeat([[value(iv)] for iv in db], body.n_accel, 1)


def _leads() -> tuple[Entry, ...]:
    """The regressors no estimator carries: indications for an effect the registry lacks."""
    def lead(name, regressor, fn):
        return Entry(name, "lead", "accel", regressor, None, fn)

    def spin(db):
        return np.array([np.linalg.norm(iv.fit.mean_rate()) for iv in db])

    return (
        lead("spin_squared", "|Omega|^2, (rad/s)^2",
             lambda db, sols, body, fit: np.repeat([[float(np.sum(iv.fit.mean_rate() ** 2))] for iv in db],
                                                   body.n_accel, 1)),
        lead("time", "time since the first interval, h",
             lambda db, sols, body, fit: np.repeat([[(0.5 * (iv.t0_s + iv.t1_s) - db[0].t0_s) / 3600.0] for iv in db],
                                                   body.n_accel, 1)),
        lead("spin_rate", "|Omega|, rad/s",
             lambda db, sols, body, fit: _common(db, body, lambda iv: float(np.linalg.norm(iv.fit.mean_rate())))),
        lead("box_temperature_rate", "dT_b/dt, degC/s",
             lambda db, sols, body, fit: _common(db, body, lambda iv: iv.box_temperature_rate_degC_s)),
        lead("hpt_rate", "dHPT/dt, bar/s", lambda db, sols, body, fit: _common(db, body, lambda iv: iv.hpt_rate_bar_s)),
        lead("bus_voltage_rate", "dV/dt, V/s",
             lambda db, sols, body, fit: _common(db, body, lambda iv: iv.bus_voltage_rate_V_s)),
        # The slosh and the liquid's c.m. settle after a firing: a residual decaying with the time since.
        lead("after_firing", "exp(-(time since the latest firing) / 600 s)",
             lambda db, sols, body, fit: _common(db, body, lambda iv: float(np.exp(-iv.since_firing_s / 600.0))
                                                 if np.isfinite(iv.since_firing_s) else 0.0)),
        lead("box_temperature_squared", "(T_b - mean)^2, degC^2",
             lambda db, sols, body, fit: np.repeat(
                 [[(iv.box_temperature_degC - np.mean([v.box_temperature_degC for v in db])) ** 2] for iv in db],
                 body.n_accel, 1)),
        Entry("spin_rate", "lead", "torque", "|Omega|, rad/s", None, torque=lambda db, st, onset: spin(db)),
        Entry("hpt_squared", "lead", "torque", "HPT^2, bar^2 (a leak not proportional to pressure)", None,
              torque=lambda db, st, onset: np.array([iv.hpt_bar for iv in db]) ** 2),
        Entry("after_firing", "lead", "torque", "exp(-(time since the latest firing) / 600 s)", None,
              torque=lambda db, st, onset: np.exp(-np.nan_to_num(np.array([iv.since_firing_s for iv in db]),
                                                                 nan=np.inf) / 600.0)),  # no firing before: 0
    )


def _effects() -> tuple[Entry, ...]:
    """Every registry effect, with its interval regressor (a sensor effect whose signals are interval
    quantities) or its torque regressor (a torque effect, about the spin axis)."""
    out = []
    for e in fx.REGISTRY.values():
        if e.target == "torque":
            out.append(Entry(e.name, "effect", "torque", e.regressor_name + " (about the spin axis)", e.name,
                             torque=lambda db, st, onset, name=e.name: torque_column(name, st, onset)))
        else:
            interval = ((lambda db, sols, body, fit, name=e.name: er.regressor(name, db, sols, body, fit))
                        if er.has_interval_regressor(e.name) else None)
            out.append(Entry(e.name, "effect", e.target, e.regressor_name, e.name, interval))
    return tuple(out)


def _signals(accel_names: tuple[str, ...]) -> tuple[Entry, ...]:
    """Every traced signal of every target, as the term the model file would carry."""
    out = []
    for target in fx.traced.TARGETS:
        for s in fx.traced.dictionary(target, accel_names):
            term = fx.traced.name(target, s.name)
            interval = None
            if target != "torque" and s.family in INTERVAL_FAMILIES and er.has_interval_regressor(term):
                interval = lambda db, sols, body, fit, term=term: er.regressor(term, db, sols, body, fit)  # noqa: E731
            out.append(Entry(term, "signal", target, f"{s.name}: {s.meaning} ({s.unit})", term, interval, signal=s))
    return tuple(out)


@lru_cache(maxsize=None)
def entries(accel_names: tuple[str, ...] = fx.traced.SLOSHSAT_ACCELS) -> tuple[Entry, ...]:
    """The whole dictionary for a body's accelerometers: the registry's effects, the leads, the traced signals."""
    return _effects() + _leads() + _signals(tuple(accel_names))


@dataclass(frozen=True)
class Candidate:
    """One candidate's regressor over the intervals: its entry's name, description, registry effect
    (or None), values (J, M) for an accelerometer candidate or (J, 3) for a gyro one, or (J,) about
    the spin axis for a torque candidate."""

    name: str
    regressor: str
    effect: str | None
    values: np.ndarray
    kind: str = "accel"


def batch_candidates(db: list[IntervalData], sols: list, body: Body, fit) -> dict[str, Candidate]:
    """The batch intervals' candidates: every effect and lead with an interval regressor, evaluated on
    the intervals (the state from the current joint fit); constant or undefined ones dropped."""
    out = {}
    for e in entries(tuple(body.accel_names)):
        if e.kind == "signal" or e.target == "torque" or e.interval is None:
            continue
        v = np.asarray(e.interval(db, sols, body, fit), float)
        width = body.n_accel if e.target == "accel" else 3
        if v.shape == (len(db), width) and np.all(np.isfinite(v)) and np.ptp(v, axis=0).max() > 0:
            out[e.name] = Candidate(e.name, e.regressor, e.term, v, e.target)
    return out


def torque_candidates(db: list[IntervalData], st: SpinTorques, leak_onset_s: float, body: Body | None = None,
                      sols: list | None = None) -> dict[str, Candidate]:
    """The spin-axis torque's candidates: the registry's torque effects and the leads and, with the
    body, the traced torque signals as interval means about the spin axis; constant ones dropped."""
    out = []
    names = tuple(body.accel_names) if body is not None else fx.traced.SLOSHSAT_ACCELS
    for e in entries(names):
        if e.target == "torque" and e.torque is not None:
            out.append(Candidate(e.name, e.regressor, e.term, e.torque(db, st, leak_onset_s), "torque"))
    if body is not None:
        ctx = interval_context(db, sols if sols is not None else [None] * len(db), body, None)
        for e in entries(names):
            if e.kind != "signal" or e.target != "torque":
                continue
            try:
                g = np.broadcast_to(fx.get(e.name).regressor(ctx), (len(db), 3))
            except (fx.SignalError, AttributeError, TypeError):
                continue
            s = e.signal
            out.append(Candidate(e.name, f"{s.name}: {s.meaning} ({s.unit}), about the spin axis", e.name,
                                 np.einsum("jk,jk->j", g, st.spin_axis), "torque"))
    return {c.name: c for c in out if np.all(np.isfinite(c.values)) and np.ptp(c.values) > 0}


def signals(target: str, accel_names: tuple[str, ...], interval: bool = False) -> list[str]:
    """The traced signals' names (effects/traced.py) a residual of this target is regressed on; with
    interval, only those the batch intervals can see (INTERVAL_FAMILIES, an interval regressor)."""
    return [e.signal.name for e in entries(tuple(accel_names))
            if e.kind == "signal" and e.target == target and (not interval or e.interval is not None)]
