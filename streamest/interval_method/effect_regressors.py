"""Registry effects (model/effects.py) as regressors of the joint Eq. 20 fit, one value per interval.

The batch path's counterpart of the effects' regressors: interval means of the quantity each
effect is proportional to, per accelerometer (J, M) or per gyro axis (J, 3). A model file that
declares an effect makes the batch fit estimate it (run.batch(model=...)); the diagnosis tests
the same builders as candidates.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..config.body import Body
from ..model.effects import tilt_directions
from . import cm_rate, global_fit
from .database import IntervalData

NOMINAL_BUS_V = 28.0


def cross_axis(db, sols, body: Body, fit, second: bool = False) -> np.ndarray:
    """Mean specific force along each sensor's tilt direction (misalignment), m/s^2; second: the other perpendicular."""
    S, R = body.stack("direction"), body.stack("position_m")
    P = tilt_directions(S)
    if second:
        P = np.cross(S, P)
    out = []
    for iv in db:
        d = fit.cm_at(float(np.linalg.norm(iv.fit.mean_rate())))
        rates, rd = iv.fit.rates(iv.t_s), iv.fit.rate_dots(iv.t_s)
        out.append(cm_rate.mean_readings(P, R, d, rates, rd, -fit.gyro_bias_rad_s))
    return np.array(out)


# effect name -> (kind, builder(db, sols, body, fit) -> (J, M) or (J, 3))
BUILDERS: dict[str, tuple[str, Callable]] = {
    "accel_bias_bus_voltage": ("accel", lambda db, sols, body, fit: np.repeat(
        [[iv.bus_voltage_V - NOMINAL_BUS_V] for iv in db], body.n_accel, 1)),
    "accel_thermal_lag": ("accel", lambda db, sols, body, fit: np.array([iv.temperature_rate_degC_s for iv in db])),
    "accel_scale_quadratic": ("accel", lambda db, sols, body, fit: np.array([s.predicted_m_s2 ** 2 for s in sols])),
    "accel_misalignment": ("accel", lambda db, sols, body, fit: cross_axis(db, sols, body, fit)),
    "gyro_scale": ("gyro", lambda db, sols, body, fit: np.array([iv.fit.mean_rate() for iv in db])),
}


def regressors(effects: list[str], db: list[IntervalData], sols: list, body: Body,
               fit: global_fit.GlobalFit) -> tuple[dict, dict]:
    """(extra, extra_gyro) for global_fit.fit: the declared effects that have an interval regressor."""
    extra, extra_gyro = {}, {}
    for name in effects:
        if name in BUILDERS:
            kind, build = BUILDERS[name]
            (extra if kind == "accel" else extra_gyro)[name] = np.asarray(build(db, sols, body, fit), float)
    return extra, extra_gyro


def fit_carried(effects: list[str], db: list[IntervalData], sols: list, body: Body,
                base: global_fit.GlobalFit | None = None) -> tuple[global_fit.GlobalFit, dict[str, str]]:
    """The joint Eq. 20 fit with the declared effects it can carry (state from the fit without
    them), and why it leaves out the others.

    Effects join one at a time. Adding a regressor to a converged least-squares fit cannot raise
    its residual, so one that does means the fit did not converge with it: a gyro scale
    (extra_gyro) reached coefficients of -1782 on interval means where the EKF found 1e-2.
    """
    base = base if base is not None else global_fit.fit(db, body)
    current, carried, not_carried = base, [], {}
    for name in effects:
        if name not in BUILDERS:
            continue
        try:
            extra, extra_gyro = regressors(carried + [name], db, sols, body, base)
            f = global_fit.fit(db, body, extra=extra or None, extra_gyro=extra_gyro or None)
        except ValueError as exc:
            not_carried[name] = f"the batch fit failed with it: {exc}"
            continue
        if f.residual_std_m_s2 <= current.residual_std_m_s2 * (1 + 1e-9):
            current, carried = f, carried + [name]
        else:
            not_carried[name] = (f"the batch fit with it did not converge (residual std x "
                                 f"{f.residual_std_m_s2 / current.residual_std_m_s2:.3g}): the interval means cannot carry it")
    return current, not_carried


def torque_column(effect: str, st, leak_onset_s: float) -> np.ndarray:
    """A registry torque effect's regressor about each interval's spin axis (J,): the effect's
    torque vector per unit coefficient (model.effects), at the interval's middle, along the axis."""
    from ..model import effects as fx

    ctx = fx.EffectContext(time_since_leak_s=st.t_mid_s - leak_onset_s)
    return np.einsum("jk,jk->j", np.asarray(fx.get(effect).regressor(ctx), float), st.spin_axis)
