"""The filter kernel's bundles from a model file's layout and a body (models.Index, models.Terms)."""

from __future__ import annotations

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..effects import compiled
from ..spec.model_file import BLOCKS, StateLayout
from . import models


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
