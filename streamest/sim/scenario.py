"""Simulation scenarios: passes (telemetry windows), their initial motion, manoeuvres, tank
openings and telemetry gaps, loaded from config/scenarios/*.toml.

Times are seconds of mission time (the recording's clock) unless a key is relative to its pass.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..config.builtin import resolve_scenario
from ..config.tables import ConfigError, Table


@dataclass(frozen=True)
class Manoeuvre:
    """A thruster firing: either an explicit pair and duration, or a target spin rate."""

    t_s: float  # mission time of the start
    pair: str | None = None
    duration_s: float | None = None
    spin_to_rad_s: float | None = None  # the simulator picks the pair and the duration


@dataclass(frozen=True)
class Gap:
    """A telemetry dropout: no frames or housekeeping in [t_s, t_s + duration_s)."""

    t_s: float
    duration_s: float


@dataclass(frozen=True)
class Pass:
    """One telemetry window (the MSS switched on), with the motion at its start."""

    index: int
    start_s: float
    duration_s: float
    spin_rad_s: float | None  # about the major principal axis e3; None: continue the motion
    nutation_rad_s: float = 0.0
    nutation_phase_deg: float = 0.0
    temperature_offset_degC: float = 0.0
    manoeuvres: tuple[Manoeuvre, ...] = ()
    gaps: tuple[Gap, ...] = ()

    @property
    def end_s(self) -> float:
        """Mission time at which the pass ends."""
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class TankOpen:
    """A propulsion tank opened: HPT jumps to hpt_bar, with a valve activation."""

    t_s: float
    name: str
    hpt_bar: float


@dataclass(frozen=True)
class Scenario:
    """A whole simulated data set: passes, tank openings and world overrides."""

    name: str
    description: str
    source: str
    world_path: Path | None
    seed: int
    passes: tuple[Pass, ...]
    tank_openings: tuple[TankOpen, ...] = ()
    hpt_initial_bar: float = 0.0
    torque_N_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # tank axes
    torque_principal_N_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    overrides: dict = field(default_factory=dict)

    @property
    def telemetry_s(self) -> float:
        """Total pass time, s."""
        return float(sum(p.duration_s for p in self.passes))

    def truncated(self, hours: float) -> "Scenario":
        """The scenario limited to `hours` of telemetry (a single pass is stretched or cut)."""
        if hours <= 0:
            raise ConfigError(f"--hours must be > 0, got {hours}")
        limit = hours * 3600.0
        if len(self.passes) == 1:
            return replace(self, passes=(replace(self.passes[0], duration_s=limit),))
        kept, total = [], 0.0
        for p in self.passes:
            if total >= limit:
                break
            d = min(p.duration_s, limit - total)
            kept.append(replace(p, duration_s=d))
            total += d
        return replace(self, passes=tuple(kept))


def _manoeuvre(t: Table, pass_start: float) -> Manoeuvre:
    m = Manoeuvre(
        t_s=pass_start + t.float("t_s", min=0.0),
        pair=t.str("pair", None) if t.has("pair") else None,
        duration_s=t.float("duration_s", None, positive=True) if t.has("duration_s") else None,
        spin_to_rad_s=t.float("spin_to_rad_s") if t.has("spin_to_rad_s") else None,
    )
    if (m.spin_to_rad_s is None) == (m.pair is None):
        raise t.error("pair", "give either spin_to_rad_s, or pair with duration_s")
    if m.pair is not None and m.duration_s is None:
        raise t.error("duration_s", "missing key (needed with pair)")
    t.finish()
    return m


def _gap(t: Table, pass_start: float) -> Gap:
    g = Gap(pass_start + t.float("t_s", min=0.0), t.float("duration_s", positive=True))
    t.finish()
    return g


def _tank_open(t: Table) -> TankOpen:
    o = TankOpen(3600.0 * t.float("t_h") if t.has("t_h") else t.float("t_s"), t.str("name"),
                 t.float("hpt_bar", min=0.0))
    t.finish()
    return o


def _pass(t: Table, index: int) -> Pass:
    start = t.float("start_s", 0.0, min=0.0) if not t.has("start_h") else 3600.0 * t.float("start_h", min=0.0)
    if t.has("duration_h"):
        duration = 3600.0 * t.float("duration_h", positive=True)
    else:
        duration = t.float("duration_s", positive=True)
    p = Pass(
        index=index, start_s=start, duration_s=duration,
        spin_rad_s=t.float("spin_rad_s") if t.has("spin_rad_s") else None,
        nutation_rad_s=t.float("nutation_rad_s", 0.0, min=0.0),
        nutation_phase_deg=t.float("nutation_phase_deg", 0.0),
        temperature_offset_degC=t.float("temperature_offset_degC", 0.0),
        manoeuvres=tuple(sorted((_manoeuvre(m, start) for m in t.tables("manoeuvre", [])), key=lambda m: m.t_s)),
        gaps=tuple(_gap(g, start) for g in t.tables("gap", [])),
    )
    if index == 0 and p.spin_rad_s is None:
        raise t.error("spin_rad_s", "missing key (the first pass must give the initial spin)")
    t.finish()
    return p


def scenario_from_table(root: Table) -> Scenario:
    """Build a Scenario from a parsed TOML table, validating every key."""
    passes = tuple(_pass(t, i) for i, t in enumerate(root.tables("pass")))
    if not passes:
        raise root.error("pass", "at least one [[pass]] is needed")
    for a, b in zip(passes, passes[1:]):
        if b.start_s < a.end_s:
            raise root.error("pass", f"pass {b.index} starts at {b.start_s} s, before pass {a.index} "
                                     f"ends at {a.end_s} s")
    tq = root.table("torque", {})
    overrides = {}
    if root.has("inertia_kg_m2"):
        overrides["inertia_kg_m2"] = root.array("inertia_kg_m2", (3, 3))
    for key in ("nutation_damping_time_s", "hpt_exhaustion_h"):
        if root.has(key):
            overrides[key] = root.float(key, min=0.0)
    # No `world` key: the built-in truth (config/sloshsat_sim.toml); a path is relative to this file.
    world = root.str("world", "")
    scen = Scenario(
        name=root.str("name", Path(root.source).stem),
        description=root.str("description", ""),
        source=root.source,
        world_path=(Path(root.source).parent / world) if world else None,
        seed=root.int("seed", 0, min=0),
        passes=passes,
        tank_openings=tuple(sorted((_tank_open(o) for o in root.tables("tank_open", [])),
                                   key=lambda o: o.t_s)),
        hpt_initial_bar=root.float("hpt_bar", 0.0, min=0.0),
        torque_N_m=tq.vector("constant_N_m", default=[0.0, 0.0, 0.0]),
        torque_principal_N_m=tq.vector("principal_N_m", default=[0.0, 0.0, 0.0]),
        overrides=overrides,
    )
    tq.finish()
    root.finish()
    return scen


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name ('pass', 'case1', ...) or a scenario TOML file."""
    return scenario_from_table(Table.load(resolve_scenario(name_or_path)))


MAX_HOURS = 240.0  # ten days: about 2.3 GB of recording at 30 Hz, and a few hours to simulate


def check_hours(hours: float | None) -> None:
    """Refuse a pass length that is not a positive, finite number of hours up to MAX_HOURS (None: the scenario's own)."""
    if hours is not None and not (math.isfinite(hours) and hours > 0):
        raise ValueError(f"hours: {hours} is not a positive, finite number of hours")
    if hours is not None and hours > MAX_HOURS:
        raise ValueError(f"hours: {hours:g} is more than the {MAX_HOURS:g} h (ten days) a simulation may cover")
