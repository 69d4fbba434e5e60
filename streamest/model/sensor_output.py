"""The accelerometer output model, Eq. 1, and the analog 3 Hz low-pass ahead of the ADC.

    a_in  = counts * counts_to_m_s2                     (nominal ADC scale)
    a_out = b4(T) + SF4(T) a_in = a_n + a_err           (1)

b4 and SF4 are fourth-order polynomials in (T - T_ref), T the accelerometer temperature (degC),
coefficients lowest order first. The simulator inverts Eq. 1 to produce raw counts; preprocessing
applies it forward.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import signal

SWITCH_ON_S = 500.0  # the paper: the initial heating of the accelerometers at switch-on lasts about 500 s


def poly4(coeffs: np.ndarray, dT_degC: np.ndarray) -> np.ndarray:
    """Evaluate sum_k c_k dT^k (k = 0..4) elementwise; coeffs (5,) or (M, 5) with dT (..., M)."""
    c = np.asarray(coeffs, float)
    x = np.asarray(dT_degC, float)
    out = np.zeros(np.broadcast_shapes(x.shape, c.shape[:-1]))
    for k in range(c.shape[-1] - 1, -1, -1):  # Horner
        out = out * x + c[..., k]
    return out


def counts_to_output(counts: np.ndarray, temperature_degC: np.ndarray, counts_to_m_s2: np.ndarray,
                     bias_poly: np.ndarray, scale_poly: np.ndarray, t_ref_degC: np.ndarray) -> np.ndarray:
    """Eq. 1 forward: raw counts (N, M) and sensor temperatures (N, M) to a_out (N, M), m/s^2."""
    dT = np.asarray(temperature_degC, float) - t_ref_degC
    a_in = np.asarray(counts, float) * counts_to_m_s2
    return poly4(bias_poly, dT) + poly4(scale_poly, dT) * a_in


def output_to_input(a_out_m_s2: np.ndarray, temperature_degC: np.ndarray, bias_poly: np.ndarray,
                    scale_poly: np.ndarray, t_ref_degC: np.ndarray) -> np.ndarray:
    """Eq. 1 inverted: a_in = (a_out - b4(T)) / SF4(T), m/s^2 (before the ADC)."""
    dT = np.asarray(temperature_degC, float) - t_ref_degC
    return (np.asarray(a_out_m_s2, float) - poly4(bias_poly, dT)) / poly4(scale_poly, dT)


@lru_cache(maxsize=16)
def lowpass_sos(cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> np.ndarray:
    """Second-order sections of the Butterworth low-pass that models the analog anti-alias filter."""
    return signal.butter(order, cutoff_hz, fs=sample_rate_hz, output="sos")


def lowpass_group_delay_s(cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> float:
    """Group delay of the low-pass at zero frequency, s: the time lag of slow signals."""
    b, a = signal.sos2tf(lowpass_sos(cutoff_hz, sample_rate_hz, order))
    _, gd = signal.group_delay((b, a), w=[1e-6], fs=sample_rate_hz)
    return float(gd[0]) / sample_rate_hz


def lowpass_noise_gain(cutoff_hz: float, sample_rate_hz: float, order: int = 2) -> float:
    """rms of the filter's output for unit-rms white input (sqrt of the sum of h^2)."""
    impulse = np.zeros(4096)
    impulse[0] = 1.0
    h = signal.sosfilt(lowpass_sos(cutoff_hz, sample_rate_hz, order), impulse)
    return float(np.sqrt(np.sum(h * h)))


class LowPass:
    """A stateful low-pass over columns, fed span by span with no look-ahead."""

    def __init__(self, cutoff_hz: float, sample_rate_hz: float, columns: int, order: int = 2) -> None:
        self.sos = lowpass_sos(cutoff_hz, sample_rate_hz, order)
        self.zi: np.ndarray | None = None
        self.columns = columns

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter x (N, columns) continuing from the previous call's state."""
        if self.zi is None:
            # Start in steady state on the first sample, as a filter powered long before would be.
            zi0 = signal.sosfilt_zi(self.sos)  # (sections, 2)
            self.zi = zi0[:, :, None] * x[0][None, None, :]
        y, self.zi = signal.sosfilt(self.sos, x, axis=0, zi=self.zi)
        return y

    def reset(self) -> None:
        """Forget the state (sensor switched off)."""
        self.zi = None
