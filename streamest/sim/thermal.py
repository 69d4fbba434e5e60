"""Accelerometer, electronics-box and gyro-block temperatures: switch-on heating and slow drift.

    T(t) = T_op + offset + A sin(2 pi t / P + phi) + drift (t - t_on) - (T_op - T_cold) exp(-(t - t_on)/tau)

with t_on the pass start (MSS switch-on); the exponential is the ~500 s switch-on heating.
"""

from __future__ import annotations

import numpy as np

from .world import World


def _profile(t, t_on, op, cold, tau, amp, period, phase_rad, drift_per_s, offset):
    dt = t - t_on
    heat = np.exp(-dt / tau)
    w = 2 * np.pi / period
    T = op + offset + amp * np.sin(w * t + phase_rad) + drift_per_s * dt - (op - cold) * heat
    dT = amp * w * np.cos(w * t + phase_rad) + drift_per_s + (op - cold) * heat / tau
    return T, dT


def accel_temperatures(t_s: np.ndarray, t_on_s: float, offset_degC: float, world: World
                       ) -> tuple[np.ndarray, np.ndarray]:
    """True accelerometer temperatures (N, M), degC, and their rates (N, M), degC/s."""
    t = np.asarray(t_s, float)[:, None]
    a = world.accel
    op = np.array([x.operating_degC for x in a])
    cold = np.array([x.cold_degC for x in a])
    phase = np.deg2rad([x.drift_phase_deg for x in a])
    drift = np.array([x.drift_per_h_degC for x in a]) / 3600.0
    return _profile(t, t_on_s, op, cold, world.accel_heating_time_s, world.temperature_drift_amplitude_degC,
                    world.temperature_drift_period_s, phase, drift, offset_degC)


def box_temperature(t_s: np.ndarray, t_on_s: float, offset_degC: float, world: World) -> np.ndarray:
    """True electronics-box temperature T_b (N,), degC."""
    b = world.box
    T, _ = _profile(np.asarray(t_s, float), t_on_s, b["operating_degC"], b["cold_degC"], b["heating_time_s"],
                    b["drift_amplitude_degC"], b["drift_period_s"], np.deg2rad(b["drift_phase_deg"]), 0.0,
                    offset_degC)
    return T


def gyro_temperature(t_s: np.ndarray, t_on_s: float, offset_degC: float, world: World) -> np.ndarray:
    """True gyro-block temperature (N,), degC: the gyros' own heating after switch-on and their drift;
    nan where the world's unit does not telemeter it (no [gyro_block])."""
    g = world.gyro_block
    if g is None:
        return np.full(len(np.atleast_1d(t_s)), np.nan)
    T, _ = _profile(np.asarray(t_s, float), t_on_s, g["operating_degC"], g["cold_degC"], g["heating_time_s"],
                    g["drift_amplitude_degC"], g["drift_period_s"], np.deg2rad(g["drift_phase_deg"]), 0.0,
                    offset_degC)
    return T
