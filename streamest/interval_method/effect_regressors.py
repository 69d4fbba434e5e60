"""The effects (streamest/effects/) as regressors of the joint Eq. 20 fit, one value per interval.

The batch path's counterpart of the EKF's terms: each effect's own term evaluated on the
intervals' signals (interval_context), per accelerometer (J, M) or per gyro axis (J, 3). A model
file that declares an effect makes the batch fit estimate it (run.batch(model=...)); the
diagnosis tests the same regressors as candidates. An effect whose signals are not interval
quantities (a once-per-revolution phase averages out over an interval) has no interval regressor.
"""

from __future__ import annotations

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..channels import SCALAR
from ..preprocess import context
from . import cm_rate, global_fit
from .database import IntervalData


def force_along(db: list[IntervalData], body: Body, fit, P: np.ndarray) -> np.ndarray:
    """Eq. 16's mean specific force along the directions P (M, 3) per interval (J, M), at the fit's c.m. and rate."""
    R = body.stack("position_m")
    out = []
    for iv in db:
        d = fit.cm_at(float(np.linalg.norm(iv.fit.mean_rate())))
        rates, rd = iv.fit.rates(iv.t_s), iv.fit.rate_dots(iv.t_s)
        out.append(cm_rate.mean_readings(P, R, d, rates, rd, -fit.gyro_bias_rad_s))
    return np.array(out)


def _dynamics_means(db: list[IntervalData]) -> dict[str, np.ndarray]:
    """name -> (J, 1) or (J, M) interval means of the housekeeping dynamics (nan where an interval has none)."""
    keys = next((iv.dynamics for iv in db if iv.dynamics), {})
    return {k: np.array([np.atleast_1d(iv.dynamics[k]) if k in iv.dynamics else np.full(np.size(v), np.nan)
                         for iv in db], float) for k, v in keys.items()}


def interval_context(db: list[IntervalData], sols: list, body: Body, fit) -> fx.EffectContext:
    """The telemetry context (preprocess/context.py) as interval means (J rows): Eq. 16's readings at
    the fitted c.m. and rate, the rate, and the housekeeping (force_along_m_s2 is per effect: see regressor)."""
    col = lambda f: np.array([[f(iv)] for iv in db], float)  # noqa: E731
    return context.build(
        body,
        reading_m_s2=lambda: np.array([s.predicted_m_s2 for s in sols]),
        rate_rad_s=lambda: np.array([iv.fit.mean_rate() for iv in db]),
        accel_temperature_degC=lambda: np.array([iv.temperature_degC for iv in db]),
        accel_temperature_rate_degC_s=lambda: np.array([iv.temperature_rate_degC_s for iv in db]),
        # every scalar channel (channels.py), as its interval mean
        **{c: (lambda c=c: col(lambda iv: iv.channels[c])) for c in SCALAR},
        # the traced terms' signals (effects/traced.py), as interval means
        housekeeping_dynamics=lambda: _dynamics_means(db),
        time_s=lambda: col(lambda iv: 0.5 * (iv.t0_s + iv.t1_s)),
        # an interval's best reading is Eq. 16's at the joint fit's c.m. and rate (the regressor of its
        # scale factor; without a fit, at each interval's own Eq. 18 solution): its measured mean is the data
        measured_reading_m_s2=lambda: (force_along(db, body, fit, body.stack("direction")) if fit is not None
                                       else np.array([s.predicted_m_s2 for s in sols])),
        measured_rate_rad_s=lambda: np.array([iv.fit.mean_rate() for iv in db]))


def regressor(name: str, db: list[IntervalData], sols: list, body: Body, fit) -> np.ndarray | None:
    """The effect's interval regressor, (J, M) for an accelerometer effect or (J, 3) for a gyro one;
    None where its signals are not interval quantities."""
    e = fx.get(name)
    if e.target == "torque":
        return None
    ctx = interval_context(db, sols, body, fit)
    if e.direction is not None:
        P = e.direction(body.stack("direction"))
        ctx = ctx.with_signals(force_along_m_s2=lambda: force_along(db, body, fit, P))
    try:
        g = e.regressor(ctx)
    except fx.SignalError:
        return None
    return np.array(np.broadcast_to(g, (len(db), body.n_accel if e.target == "accel" else 3)), float)


def has_interval_regressor(name: str) -> bool:
    """Whether the batch fit can carry the effect: its target is a sensor and its signals are interval quantities."""
    e = fx.get(name)
    return e.target != "torque" and set(e.signals) <= set(context.STAGES["intervals"])


def regressors(effects: list[str], db: list[IntervalData], sols: list, body: Body,
               fit: global_fit.GlobalFit) -> tuple[dict, dict]:
    """(extra, extra_gyro) for global_fit.fit: the declared effects that have an interval regressor."""
    extra, extra_gyro = {}, {}
    for name in effects:
        if has_interval_regressor(name):
            (extra if fx.get(name).target == "accel" else extra_gyro)[name] = regressor(name, db, sols, body, fit)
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
        if not has_interval_regressor(name):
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
    """A torque effect's regressor about each interval's spin axis (J,): the effect's torque
    vector per unit coefficient (its term), at the interval's middle, along the axis."""
    ctx = fx.EffectContext(time_since_leak_s=np.asarray(st.t_mid_s - leak_onset_s, float)[:, None],
                           **({} if st.rate_rad_s is None else {"rate_rad_s": np.asarray(st.rate_rad_s, float)}))
    g = np.broadcast_to(fx.get(effect).regressor(ctx), st.spin_axis.shape)
    return np.einsum("jk,jk->j", g, st.spin_axis)
