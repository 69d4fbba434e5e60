"""High pressure, gas leak and thrusters: the external torque and force on the body.

HPT: each tank opening sets the pressure, which then decays linearly to exhaustion (the paper:
complete exhaustion after about 35 h). Leak force and torque are proportional to HPT.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.inertia import nutation_ratio, principal_axes
from .scenario import Scenario
from .world import World


@dataclass(frozen=True)
class Firing:
    """A thruster pair firing over [t_s, t_s + duration_s)."""

    t_s: float
    duration_s: float
    pair: str
    torque_N_m: np.ndarray
    force_N: np.ndarray


def hpt_bar(t_s: np.ndarray, scenario: Scenario, world: World) -> np.ndarray:
    """True high pressure at times t_s, bar."""
    t = np.asarray(t_s, float)
    rate = 1.0 / (world.hpt_exhaustion_h * 3600.0)
    times = [0.0] + [o.t_s for o in scenario.tank_openings]
    levels = [scenario.hpt_initial_bar] + [o.hpt_bar for o in scenario.tank_openings]
    out = np.zeros_like(t)
    for t0, p0, t1 in zip(times, levels, times[1:] + [np.inf]):
        sel = (t >= t0) & (t < t1)
        out[sel] = np.maximum(0.0, p0 * (1.0 - (t[sel] - t0) * rate))
    return out


def thrust(t_s: np.ndarray, firings: list[Firing]) -> tuple[np.ndarray, np.ndarray]:
    """Torque (N, 3), N m, and force (N, 3), N, of the thrusters firing at t_s."""
    t = np.asarray(t_s, float)
    tau = np.zeros((t.size, 3))
    force = np.zeros((t.size, 3))
    for f in firings:
        on = (t >= f.t_s) & (t < f.t_s + f.duration_s)
        if on.any():
            tau[on] += f.torque_N_m
            force[on] += f.force_N
    return tau, force


def leak(hpt: np.ndarray, world: World) -> tuple[np.ndarray, np.ndarray]:
    """Leak torque (N, 3), N m, and force (N, 3), N, proportional to HPT."""
    h = np.asarray(hpt, float)[:, None]
    return h * world.leak_torque_N_m_per_bar, h * world.leak_force_N_per_bar


def plan_spin_change(world: World, spin_now: float, spin_to: float, t_s: float,
                     sample_rate_hz: float) -> list[Firing]:
    """Firings that take the spin about e3 from spin_now to spin_to, in whole samples.

    The burn is split in two halves whose centres are half a nutation period apart, the usual
    way to change spin without exciting nutation: the transverse part of the thrusters' torque
    (they are aligned with tank axes, not with the principal axes) cancels between the halves.
    """
    p = principal_axes(world.inertia_kg_m2)
    e3 = p.axes[:, 2]
    dw = spin_to - spin_now
    name, thr = max(world.thrusters.items(), key=lambda kv: np.sign(dw) * (kv[1].torque_N_m @ e3))
    along = float(thr.torque_N_m @ e3)
    if np.sign(along) != np.sign(dw) or along == 0:
        raise ValueError(f"no thruster pair turns the spin from {spin_now} to {spin_to} rad/s")
    samples = max(1, int(round(p.C * abs(dw) / abs(along) * sample_rate_hz)))
    first = samples // 2
    if first == 0:
        return [Firing(t_s, samples / sample_rate_hz, name, thr.torque_N_m, thr.force_N)]
    second = samples - first
    n_mid = abs(spin_now + 0.5 * dw) * nutation_ratio(p.A, p.B, p.C)
    gap = np.pi / max(n_mid, 1e-6)
    centre_gap_samples = int(round(gap * sample_rate_hz))
    start2 = t_s + (first / 2 + centre_gap_samples - second / 2) / sample_rate_hz
    start2 = t_s + np.ceil((start2 - t_s) * sample_rate_hz - 1e-9) / sample_rate_hz
    return [Firing(t_s, first / sample_rate_hz, name, thr.torque_N_m, thr.force_N),
            Firing(start2, second / sample_rate_hz, name, thr.torque_N_m, thr.force_N)]
