"""The filter kernel's bundles from a model file and a body (models.Index, Terms, Geometry; filter.Tuning)."""

from __future__ import annotations

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..effects import compiled
from ..model.inertia import principal_axes
from ..model.sensor_output import lowpass_noise_gain
from ..preprocess import context
from ..spec.model_file import BLOCKS, FilterModel, StateLayout
from . import filter as kf, models


def terms(layout: StateLayout, body: Body) -> models.Terms:
    """The effects the filter kernel carries (models.Terms): kinds from the generated terms,
    coefficient starts from the layout, directions from the body's sensitive axes."""
    S = body.stack("direction")
    acc = [fx.get(n) for n in layout.state_terms if fx.get(n).target == "accel"]
    gyr = [fx.get(n) for n in layout.state_terms if fx.get(n).target == "gyro"]
    tq = [fx.get(n) for n in layout.torque_terms]
    dirs = np.zeros((len(acc), body.n_accel, 3))
    for t, e in enumerate(acc):
        if e.direction is not None:
            dirs[t] = e.direction(S)
    i64 = lambda v: np.array(v, np.int64)  # noqa: E731
    return models.Terms(
        i64([compiled.ACCEL_KINDS.index(e.name) for e in acc]),
        i64([layout.index(f"accel_term.{e.name}") for e in acc]), dirs,
        i64([e.direction is not None for e in acc]),
        i64([compiled.GYRO_KINDS.index(e.name) for e in gyr]),
        i64([layout.index(f"gyro_term.{e.name}") for e in gyr]),
        i64([compiled.TORQUE_KINDS.index(e.name) if e.state_dependent else -1 for e in tq]),
        i64([layout.index(f"torque_term.{e.name}") for e in tq]))


def index(layout: StateLayout) -> models.Index:
    """The block starts the filter kernel indexes the state by (models.Index, from the state table)."""
    lin = layout.accel_terms
    return models.Index(**{b.kernel: layout.index(b.name) for b in BLOCKS},
                        lin=layout.index(f"accel_term.{lin[0]}") if lin else -1)


def pack_inputs(rows: int, **parts: np.ndarray) -> np.ndarray:
    """(rows, models.INPUTS) per-update model inputs by name (models.INPUT; a part not given is zero)."""
    return models.INPUT.pack(parts, rows, fill=0.0)


def geometry(body: Body) -> models.Geometry:
    """What the body fixes (models.Geometry): axes, positions, gyro axes, the predicted c.m., the prior inertia."""
    p = principal_axes(body.preflight_inertia_kg_m2)
    return models.Geometry(body.stack("direction"), body.stack("position_m"), np.ascontiguousarray(body.gyro.axes),
                           body.cm_predicted_m, p.axes, body.preflight_major_moment_kg_m2,
                           p.moments_kg_m2[:2] / body.preflight_major_moment_kg_m2)


def tuning(model: FilterModel, body: Body, noise_var: tuple | None = None) -> kf.Tuning:
    """The filter's tuning (filter.Tuning) from the model file: the random walks, what a manoeuvre adds
    and lets the gyros move, the measurement noise of one update (the body's white noise through the
    low-pass, or noise_var (accel (M,), gyro (3,)) measured on the data), the gate."""
    L, nb = model.layout, model.average_frames
    q_var = L.process_noise_density ** 2
    q_boost = np.zeros(L.n)
    q_boost[L.slices["rate_rad_s"]] = model.manoeuvre_rate_density ** 2
    if L.has("torque_N_m"):
        q_boost[L.slices["torque_N_m"]] = model.manoeuvre_torque_density ** 2
    if L.has("cm_m"):
        q_boost[L.slices["cm_m"]] = model.manoeuvre_cm_density ** 2
    # Without the accelerometers (manoeuvres, switch-on) the gyros alone cannot tell the inertia
    # along the curve of equal nutation frequency: there they move only rate and torque.
    boost_gain = np.zeros(L.n)
    boost_gain[L.slices["rate_rad_s"]] = 1.0
    if L.has("torque_N_m"):
        boost_gain[L.slices["torque_N_m"]] = 1.0
    a0 = body.accelerometers[0]
    white = body.stack("noise_m_s2") / lowpass_noise_gain(a0.lowpass_hz, body.sample_rate_hz, a0.lowpass_order)
    r_accel = white ** 2 / nb
    r_gyro = np.full(3, body.gyro.noise_rad_s ** 2 / nb)
    if noise_var is not None:
        r_accel, r_gyro = noise_var
    return kf.Tuning(q_var, q_boost, boost_gain, r_accel, r_gyro, model.gate_chi2, nb / body.sample_rate_hz)


def can_estimate(term: str, body: Body) -> bool:
    """Whether a model file may declare this error term: the EKF computes its regressor from
    telemetry, or the kernel carries it from the state (a state-dependent effect)."""
    if term in fx.REGISTRY and fx.get(term).state_dependent:
        return True
    if fx.traced.is_traced(term) and fx.get(term).target == "torque":
        return True  # a torque term of telemetry: [state] torque_terms (model_inputs.torque_terms)
    return context.can_regress(term, body)
