"""The telemetry context: what effects, the EKF's linear terms and the residual tracer may read, built in one place.

One list of signals, effects/base.py TELEMETRY_SIGNALS (name -> meaning), and here who supplies
each: STAGES says which signals each stage of the data flow has. Every stage builds its context
through build(): the EKF's updates and the tracer's samples from housekeeping rows (from_rows,
housekeeping.py's columns read by name), the batch path from its interval means
(interval_method/effect_regressors.py). So a signal is computed once, the same way, wherever an
effect's term asks for it; a stage that lacks one raises effects.SignalError naming it.

Only what the EKF has before an update: a term that needs the predicted reading or the specific
force is carried by the kernel from the state (Terms), not regressed here.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..model import error_model
from ..channels import CHANNELS
from ..model.inertia import principal_axes
from ..model.kinematics import readings
from . import hk_dynamics, housekeeping

Provider = Callable[[], np.ndarray] | np.ndarray

# The signals each stage supplies (a subset of effects.TELEMETRY_SIGNALS, and of the state's
# signals where the stage has them): "updates" the EKF's, "samples" the tracer's (the EKF's
# output samples, ~1 Hz), "intervals" the batch path's interval means.
BODY_SIGNALS = ("bus_voltage_nominal_V", "sensor_azimuth_rad", "accel_reference_temperature_degC", "spin_axis")
HOUSEKEEPING_SIGNALS = (*(c.name for c in CHANNELS), "accel_temperature_rate_degC_s", "housekeeping_dynamics")
STAGES: dict[str, tuple[str, ...]] = {
    "updates": (*BODY_SIGNALS, *HOUSEKEEPING_SIGNALS, "sun_azimuth_rad", "time_since_leak_s", "time_s",
                "measured_rate_rad_s", "measured_reading_m_s2"),
    "samples": (*BODY_SIGNALS, *HOUSEKEEPING_SIGNALS, "sun_azimuth_rad", "time_s", "measured_rate_rad_s",
                "measured_reading_m_s2"),
    "intervals": (*BODY_SIGNALS, *HOUSEKEEPING_SIGNALS, "time_s", "measured_rate_rad_s", "measured_reading_m_s2",
                  "reading_m_s2", "rate_rad_s", "force_along_m_s2"),
}


def build(body: Body, **signals: Provider | None) -> fx.EffectContext:
    """The context of one stage: the body's constants and the given signals (arrays or callables
    evaluated on first use; None: the stage does not have it). Each name is a signal of
    effects.TELEMETRY_SIGNALS or STATE_SIGNALS."""
    unknown = set(signals) - set(fx.TELEMETRY_SIGNALS) - set(fx.STATE_SIGNALS)
    if unknown:
        raise ValueError(f"telemetry context: unknown signal(s) {', '.join(sorted(unknown))}")
    providers: dict[str, Provider | float] = {
        "bus_voltage_nominal_V": body.bus_nominal_V,
        "sensor_azimuth_rad": fx.sensor_azimuth_rad(body.stack("position_m")),
        "accel_reference_temperature_degC": body.stack("t_ref_degC"),
        "spin_axis": principal_axes(body.preflight_inertia_kg_m2).axes[:, 2],
    }
    providers.update({k: v for k, v in signals.items() if v is not None})
    return fx.EffectContext(**providers)


def _column(v) -> np.ndarray:
    """A per-instant signal as an (N, 1) column, so that it broadcasts against per-sensor arrays."""
    return np.asarray(v, float)[:, None]


def from_rows(rows: np.ndarray, body: Body, sun_azimuth: Callable[[], np.ndarray] | None = None,
              time_since_leak_s: np.ndarray | None = None, t_s: np.ndarray | None = None,
              gyro_rad_s: np.ndarray | None = None) -> fx.EffectContext:
    """The context at some instants from their housekeeping rows (housekeeping.columns), the sun's
    azimuth (N,) from revolution_phase, the time since the leak, and the instants' times and gyro
    rates (and Eq. 16's reading at them), where a term asks for them."""
    m = body.n_accel
    hk = housekeeping.table_of(rows, m)
    rate = None
    if gyro_rad_s is not None:
        rate = lambda: np.asarray(gyro_rad_s, float) @ np.linalg.pinv(body.gyro.axes).T  # noqa: E731
    return build(
        body,
        **{c.name: hk.of(rows, c.name) for c in CHANNELS},  # every channel (channels.py), by name
        accel_temperature_rate_degC_s=hk.of(rows, "accel_temperature_rate_degC_s"),
        housekeeping_dynamics=lambda: _dynamics_of(rows, m),
        sun_azimuth_rad=(lambda: _column(sun_azimuth())) if sun_azimuth is not None else None,
        time_since_leak_s=_column(time_since_leak_s) if time_since_leak_s is not None else None,
        time_s=_column(t_s) if t_s is not None else None,
        measured_rate_rad_s=rate,
        # Eq. 16 at the measured rate and the predicted c.m.: the accelerometers' own samples would
        # bring their noise into the regressor, which then fits part of the innovation it is tested on
        # (a reading term came out at 0.043 on every sensor of a clean pass).
        measured_reading_m_s2=(lambda: steady_reading(body, rate())) if rate is not None else None)


def _dynamics_of(rows: np.ndarray, m: int) -> dict[str, np.ndarray]:
    """The housekeeping rows' dynamics columns by name; SignalError where the rows were built without them."""
    if not housekeeping.has_dynamics(rows, m):
        raise fx.SignalError("the housekeeping rows carry no dynamics (the block builder was made without them)")
    t = housekeeping.columns(m, True)
    return {name: t.of(rows, name) for name, _w in hk_dynamics.columns(m)}


def steady_reading(body: Body, rate_rad_s: np.ndarray) -> np.ndarray:
    """Eq. 16's steady reading (N, M) at these rates (tank axes) and the body's predicted c.m."""
    z = np.zeros_like(rate_rad_s)
    return readings(body.stack("direction"), body.stack("position_m"), np.broadcast_to(body.cm_predicted_m, z.shape),
                    rate_rad_s, z, z, z, z)


def linear_regressors(terms: tuple[str, ...], rows: np.ndarray, body: Body,
                      sun_azimuth: Callable[[], np.ndarray] | None = None, **instants: np.ndarray) -> np.ndarray:
    """(N, M, K) regressors of the linear accelerometer terms at instants with these housekeeping
    rows (`instants`: t_s, gyro_rad_s, as from_rows takes them).

    Eq. 20's terms come from model.error_model, effects from their term (streamest/effects/), the
    dip shift from the rows' dip deficit: one definition each.
    """
    m = body.n_accel
    hk = housekeeping.table_of(rows, m)
    T = hk.of(rows, "accel_temperature_degC")
    eq20 = error_model.regressors(T, hk.of(rows, "box_temperature_degC"), hk.of(rows, "hpt_bar"), np.zeros_like(T))
    ctx = from_rows(rows, body, sun_azimuth, **instants)
    cols = []
    for term in terms:
        if term in error_model.TERM_KEYS:
            cols.append(eq20[..., error_model.TERM_KEYS.index(term)])
        elif term == error_model.DIP_TERM:
            cols.append(np.broadcast_to(-hk.of(rows, "dip_deficit_V"), T.shape))  # the reading drops by k per volt of dip
        else:
            if fx.get(term).target != "accel":
                raise ValueError(f"{term!r} is a {fx.get(term).target} term, not an accelerometer one")
            try:
                cols.append(np.broadcast_to(fx.get(term).regressor(ctx), T.shape))
            except fx.SignalError as exc:
                raise ValueError(f"the EKF cannot compute the regressor of effect {term!r} from telemetry: {exc}") from None
    return np.stack(cols, axis=2) if cols else np.zeros(T.shape + (0,))


def can_regress(term: str, body: Body) -> bool:
    """Whether the updates' telemetry gives an accelerometer term's regressor."""
    try:
        linear_regressors((term,), np.zeros((1, housekeeping.width(body.n_accel, True))), body, lambda: np.zeros(1),
                          t_s=np.zeros(1), gyro_rad_s=np.zeros((1, 3)))
    except (ValueError, KeyError):
        return False
    return True
