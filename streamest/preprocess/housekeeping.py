"""The housekeeping columns each update carries: one table, built causally from the 3 Hz samples.

A housekeeping row holds, for one instant, the channels of /mss/housekeeping with what the
estimators derive from them causally (nothing from the future): the dip deficit (dips.py), each
accelerometer temperature's trailing rate (rates.py) and, where a model's traced terms need them,
every channel's causal rates and lags (hk_dynamics.py). The block builder interpolates the rows to
the updates, the tracer to its samples; the telemetry context (context.py) reads them back by name.
A new housekeeping channel is one entry of COLUMNS (and its field in telemetry/schema.py).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..config.body import Body
from ..channels import CHANNELS
from ..parts import Part, Parts
from . import hk_dynamics

# (name, width: 1 or "M" for one per accelerometer, what it holds): every channel (channels.py),
# then what the rows derive from them causally; the dynamics follow.
COLUMNS: tuple[tuple[str, int | str, str], ...] = (
    *((c.name, c.width, c.doc) for c in CHANNELS),
    ("dip_deficit_V", 1, "the bus voltage's causal dip deficit below its baseline, V (dips.causal_deficit)"),
    ("accel_temperature_rate_degC_s", "M", "each accelerometer temperature's trailing rate, degC/s (rates.causal_slope)"),
)


@lru_cache(maxsize=None)
def columns(m: int, dynamics: bool = True) -> Parts:
    """The columns of a housekeeping row for M accelerometers, with or without the dynamics."""
    parts = [Part(n, m if w == "M" else int(w), doc) for n, w, doc in COLUMNS]
    if dynamics:
        parts += [Part(n, w, "a causal rate or lag of a channel (hk_dynamics.py)") for n, w in hk_dynamics.columns(m)]
    return Parts(parts, "HousekeepingRow")


def width(m: int, dynamics: bool = True) -> int:
    """Columns of a housekeeping row for M accelerometers, with or without the dynamics."""
    return columns(m, dynamics).width


def has_dynamics(rows: np.ndarray, m: int) -> bool:
    """Whether rows of this width carry the dynamics' columns."""
    return rows.shape[1] >= width(m, True)


def table_of(rows: np.ndarray, m: int) -> Parts:
    """The table of rows as built (with the dynamics or without, by their width)."""
    return columns(m, has_dynamics(rows, m))


def rows(hk, deficit: np.ndarray, slope: np.ndarray, dynamics: hk_dynamics.HkDynamics | None,
         commit: bool = True) -> np.ndarray:
    """Housekeeping rows (N, width) from the samples, their dip deficit and temperature slope and, with
    `dynamics` (which carries the lags and rates on; commit=False: a look-ahead sample, leaving it
    as it was), the dynamics' columns too."""
    m = hk.accel_temperature_degC.shape[1]
    values = {**{c.name: getattr(hk, c.name) for c in CHANNELS}, "dip_deficit_V": deficit,
              "accel_temperature_rate_degC_s": slope}
    cols = columns(m, False).pack(values, len(hk.t_s))
    if dynamics is None:
        return cols
    dyn = dynamics.step(hk.t_s, {c.name: getattr(hk, c.name) for c in CHANNELS}, deficit, commit)
    return np.column_stack([cols, dyn])


def default_row(body: Body, dynamics: bool) -> np.ndarray:
    """The row before any housekeeping has arrived: the reference temperatures, 20 degC in the box,
    no pressure, the nominal bus, no dip, no rates."""
    m = body.n_accel
    t = columns(m, dynamics)
    out = np.zeros(t.width)
    for c in CHANNELS:
        t.of(out, c.name)[:] = c.default
    t.of(out, "accel_temperature_degC")[:] = body.stack("t_ref_degC")
    t.of(out, "bus_voltage_V")[:] = body.bus_nominal_V
    return out
