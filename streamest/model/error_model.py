"""The in-flight accelerometer error model, Eq. 20, the one place it is written.

    a_err_hat = D_b + D_alpha T + D_beta T_b + D_pi HPT + D_sigma a_p
              = [1  T  T_b  HPT  a_p] [D_b  D_alpha  D_beta  D_pi  D_sigma]^T        (20)

T: accelerometer temperature (degC), T_b: MSS electronics-box temperature (degC), HPT: high-pressure
transducer (bar), a_p: the predicted reading (m/s^2). D_sigma is a scale-factor correction, the
others correct the bias. The term names are the keys used in configuration and in results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Term:
    """One term of Eq. 20: its key, paper symbol, coefficient unit and regressor name."""

    key: str
    symbol: str
    unit: str
    regressor: str


TERMS: tuple[Term, ...] = (
    Term("bias", "D_b", "m/s^2", "1"),
    Term("temperature", "D_alpha", "m/s^2/degC", "T_degC"),
    Term("box_temperature", "D_beta", "m/s^2/degC", "T_b_degC"),
    Term("hpt", "D_pi", "m/s^2/bar", "hpt_bar"),
    Term("scale", "D_sigma", "1", "a_p_m_s2"),
)
TERM_KEYS: tuple[str, ...] = tuple(t.key for t in TERMS)
# Beyond Eq. 20, the shift of a reading during a bus-voltage dip (the paper corrects it in
# preprocessing; the EKF can carry it as a linear term): k, m/s^2 per V of dip, times the dip's
# deficit (preprocess/dips.py), the reading dropping by k per volt.
DIP_TERM = "bus_voltage_dip"


def regressors(temperature_degC: np.ndarray, box_temperature_degC: np.ndarray, hpt_bar: np.ndarray,
               predicted_m_s2: np.ndarray) -> np.ndarray:
    """The regressor rows [1, T, T_b, HPT, a_p] of Eq. 20, shape (..., 5) for inputs of shape (...)."""
    T = np.asarray(temperature_degC, float)
    shape = np.broadcast_shapes(T.shape, np.shape(box_temperature_degC), np.shape(hpt_bar),
                                np.shape(predicted_m_s2))
    out = np.empty(shape + (5,))
    out[..., 0] = 1.0
    out[..., 1] = T
    out[..., 2] = box_temperature_degC
    out[..., 3] = hpt_bar
    out[..., 4] = predicted_m_s2
    return out


def error(coefficients: np.ndarray, temperature_degC: np.ndarray, box_temperature_degC: np.ndarray,
          hpt_bar: np.ndarray, predicted_m_s2: np.ndarray) -> np.ndarray:
    """Eq. 20: a_err_hat (N, M), m/s^2, from coefficients (M, 5) in TERMS order."""
    X = regressors(temperature_degC, box_temperature_degC, hpt_bar, predicted_m_s2)
    return np.einsum("...mk,mk->...m", X, np.asarray(coefficients, float))
