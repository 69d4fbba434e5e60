"""Counts to m/s^2 with the factory calibration (Eq. 1), temperatures interpolated to the frames."""

from __future__ import annotations

import numpy as np

from ..config.body import Body
from ..model.sensor_output import counts_to_output
from ..telemetry.frames import Series


def temperatures_at(frames_t_ns: np.ndarray, housekeeping: Series, body: Body) -> tuple[np.ndarray, bool]:
    """Accelerometer temperatures (N, M), degC, at the frame times; False when there is no housekeeping.

    Without housekeeping the factory reference temperature is used (the polynomials' centre), so
    Eq. 1 still gives the nominal conversion; the caller reports it.
    """
    n, m = len(frames_t_ns), body.n_accel
    if len(housekeeping) < 2:
        return np.broadcast_to(body.stack("t_ref_degC"), (n, m)).copy(), False
    th = housekeeping.t_ns.astype(float)
    T = housekeeping.accel_temperature_degC.astype(float)
    tf = frames_t_ns.astype(float)
    return np.column_stack([np.interp(tf, th, T[:, j]) for j in range(m)]), True


def to_m_s2(counts: np.ndarray, temperature_degC: np.ndarray, body: Body) -> np.ndarray:
    """Eq. 1: a_out = b4(T) + SF4(T) * counts * counts_to_m_s2, (N, M) m/s^2."""
    return counts_to_output(counts, temperature_degC, body.stack("counts_to_m_s2"), body.stack("bias_poly_m_s2"),
                            body.stack("scale_poly"), body.stack("t_ref_degC"))
