"""The simulator's truth beyond the nominal body: liquid, leak, thrusters, sensor errors, thermal,
power. Loaded from TOML (config/sloshsat_sim.toml) into validated, typed objects.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..config.body import Body, load_body
from ..config.builtin import builtin_path
from ..config.tables import ConfigError, Table
from ..model.error_model import TERM_KEYS
from .hardware import HardwareRanges, ranges_from_table

# TOML keys of the Eq. 20 coefficients, in model.error_model.TERMS order.
GYRO_BLOCK_DEFAULTS = {"operating_degC": 26.0, "cold_degC": 13.0, "heating_time_s": 600.0, "drift_amplitude_degC": 1.0,
                       "drift_period_s": 17000.0, "drift_phase_deg": 110.0, "noise_degC": 0.01}
EQ20_KEYS = ("bias_m_s2", "temperature_m_s2_per_degC", "box_temperature_m_s2_per_degC",
             "hpt_m_s2_per_bar", "scale")


@dataclass(frozen=True)
class AccelTruth:
    """One accelerometer's true in-flight errors (Eq. 20) and thermal/electrical behaviour."""

    eq20: np.ndarray  # (5,) coefficients in TERMS order
    operating_degC: float
    cold_degC: float
    drift_phase_deg: float
    drift_per_h_degC: float
    dip_shift_m_s2_per_V: float
    switch_on_bias_m_s2: float


@dataclass(frozen=True)
class Thruster:
    """A thruster pair: torque and residual force while it fires, tank axes."""

    torque_N_m: np.ndarray
    force_N: np.ndarray


@dataclass(frozen=True)
class World:
    """Everything the simulated world has: the body plus the truth of sloshsat_sim.toml."""

    body: Body
    inertia_kg_m2: np.ndarray
    cm_zero_spin_m: np.ndarray
    cm_spin_shift_m_per_rad2_s2: np.ndarray
    cm_lag_s: float
    slosh_inertia_kg_m2: float
    slosh_axis: np.ndarray | None  # None: the major principal axis of the (possibly overridden) inertia
    slosh_period_s: float
    slosh_damping_ratio: float
    slosh_cm_m_per_rad: np.ndarray
    nutation_damping_time_s: float
    leak_force_N_per_bar: np.ndarray
    leak_torque_N_m_per_bar: np.ndarray
    hpt_exhaustion_h: float
    hpt_noise_bar: float
    hpt_quantum_bar: float
    thrusters: dict[str, Thruster]
    accel: tuple[AccelTruth, ...]
    accel_heating_time_s: float
    switch_on_time_s: float
    temperature_drift_amplitude_degC: float
    temperature_drift_period_s: float
    temperature_noise_degC: float
    spike_rate_per_sample: float
    box: dict[str, float]
    power: dict[str, float]
    sun_direction_inertial: np.ndarray
    gyro_bias_rad_s: np.ndarray
    gyro_scale_error: np.ndarray  # the ideal unit's (sim/hardware.py draws a real unit's)
    hardware: HardwareRanges = field(default_factory=HardwareRanges)
    gyro_block: dict | None = None  # None: the unit does not telemeter its gyro block's temperature
    source: str = ""
    extra: dict = field(default_factory=dict)

    def with_overrides(self, **changes) -> "World":
        """A copy with some fields replaced (scenario overrides)."""
        return replace(self, **changes)

    @property
    def eq20_coefficients(self) -> np.ndarray:
        """(M, 5) Eq. 20 coefficients in body order and TERMS order."""
        return np.array([a.eq20 for a in self.accel])

    def to_dict(self) -> dict:
        """JSON-ready truth parameters (for the recording's streamest.simulation metadata)."""
        out = {}
        for k, v in asdict(self).items():
            if k in ("body", "accel", "thrusters", "extra", "hardware"):
                continue
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        out["hardware_ranges"] = {k: list(v) for k, v in asdict(self.hardware).items()}
        out["thrusters"] = {n: {"torque_N_m": t.torque_N_m.tolist(), "force_N": t.force_N.tolist()}
                            for n, t in self.thrusters.items()}
        out["accelerometers"] = {
            name: {"eq20": dict(zip(TERM_KEYS, a.eq20.tolist())),
                   **{k: v for k, v in asdict(a).items() if k != "eq20"}}
            for name, a in zip(self.body.accel_names, self.accel)}
        return out


def _accel_truth(t: Table) -> AccelTruth:
    a = AccelTruth(
        eq20=np.array([t.float(k, 0.0) for k in EQ20_KEYS]),
        operating_degC=t.float("operating_degC"),
        cold_degC=t.float("cold_degC"),
        drift_phase_deg=t.float("drift_phase_deg", 0.0),
        drift_per_h_degC=t.float("drift_per_h_degC", 0.0),
        dip_shift_m_s2_per_V=t.float("dip_shift_m_s2_per_V", 0.0),
        switch_on_bias_m_s2=t.float("switch_on_bias_m_s2", 0.0),
    )
    t.finish()
    return a


def world_from_table(root: Table, body: Body | None = None) -> World:
    """Build a World from a parsed sim TOML; the body comes from its `body` key unless given."""
    body_key = root.str("body", "sloshsat.toml")
    if body is None:
        body = load_body(Path(root.source).parent / body_key)
    mass = root.table("mass", {})
    inertia = mass.array("inertia_kg_m2", (3, 3), default=None)
    mass.finish()
    cm = root.table("cm")
    liq = root.table("liquid")
    leak = root.table("leak")
    hpt = root.table("hpt")
    thr = root.table("thrusters")
    thrusters = {}
    for name in thr.data:
        tt = thr.table(name)
        thrusters[name] = Thruster(tt.vector("torque_N_m"), tt.vector("force_N", default=[0.0, 0.0, 0.0]))
        tt.finish()
    acc = root.table("accelerometers")
    common = ("heating_time_s", "switch_on_time_s", "temperature_drift_amplitude_degC",
              "temperature_drift_period_s", "temperature_noise_degC", "spike_rate_per_sample")
    unknown = sorted(set(acc.data) - set(body.accel_names) - set(common))
    if unknown:
        raise acc.error(unknown[0], f"unknown accelerometer {unknown[0]!r}; the body "
                                    f"({body.source}) has {', '.join(body.accel_names)}")
    per = {}
    for name in body.accel_names:
        if not acc.has(name):
            raise acc.error(name, f"missing table for accelerometer {name!r} of body {body.name!r}")
        per[name] = _accel_truth(acc.table(name))
    box_t = root.table("box")
    box = {k: box_t.float(k) for k in ("operating_degC", "cold_degC", "heating_time_s",
                                       "drift_amplitude_degC", "drift_period_s", "drift_phase_deg",
                                       "noise_degC")}
    box_t.finish()
    # The gyro block's temperature (housekeeping's gyro_temperature_degC), where the unit telemeters it.
    gyro_block = None
    if root.has("gyro_block"):
        gy_t = root.table("gyro_block")
        gyro_block = {k: gy_t.float(k, v) for k, v in GYRO_BLOCK_DEFAULTS.items()}
        gy_t.finish()
    pw = root.table("power")
    power = {k: pw.float(k) for k in ("nominal_V", "drift_amplitude_V", "drift_period_s", "noise_V",
                                      "sun_dip_V", "sun_dip_cos", "sun_dip_edge", "valve_dip_V",
                                      "valve_dip_s", "temperature_dip_degC_per_V")}
    sun = pw.vector("sun_direction_inertial")
    pw.finish()
    gy = root.table("gyro")
    if liq.has("slosh_axis") and isinstance(liq.data["slosh_axis"], str):
        if liq.data["slosh_axis"] != "major":
            raise liq.error("slosh_axis", f"must be a vector or \"major\", got {liq.data['slosh_axis']!r}")
        liq.data.pop("slosh_axis")
        axis = None
    else:
        axis = liq.vector("slosh_axis")
    world = World(
        body=body,
        inertia_kg_m2=body.inertia_kg_m2 if inertia is None else inertia,
        cm_zero_spin_m=cm.vector("zero_spin_m"),
        cm_spin_shift_m_per_rad2_s2=cm.vector("spin_shift_m_per_rad2_s2", default=[0.0, 0.0, 0.0]),
        cm_lag_s=cm.float("lag_s", 60.0, positive=True),
        slosh_inertia_kg_m2=liq.float("slosh_inertia_kg_m2", 0.0, min=0.0),
        slosh_axis=None if axis is None else axis / np.linalg.norm(axis),
        slosh_period_s=liq.float("slosh_period_s", 60.0, positive=True),
        slosh_damping_ratio=liq.float("slosh_damping_ratio", 0.1, min=0.0),
        slosh_cm_m_per_rad=liq.vector("slosh_cm_m_per_rad", default=[0.0, 0.0, 0.0]),
        nutation_damping_time_s=liq.float("nutation_damping_time_s", 0.0, min=0.0),
        leak_force_N_per_bar=leak.vector("force_N_per_bar", default=[0.0, 0.0, 0.0]),
        leak_torque_N_m_per_bar=leak.vector("torque_N_m_per_bar", default=[0.0, 0.0, 0.0]),
        hpt_exhaustion_h=hpt.float("exhaustion_h", 35.0, positive=True),
        hpt_noise_bar=hpt.float("noise_bar", 0.0, min=0.0),
        hpt_quantum_bar=hpt.float("quantum_bar", 0.0, min=0.0),
        thrusters=thrusters,
        accel=tuple(per[n] for n in body.accel_names),
        accel_heating_time_s=acc.float("heating_time_s", 100.0, positive=True),
        switch_on_time_s=acc.float("switch_on_time_s", 80.0, positive=True),
        temperature_drift_amplitude_degC=acc.float("temperature_drift_amplitude_degC", 0.0),
        temperature_drift_period_s=acc.float("temperature_drift_period_s", 14400.0, positive=True),
        temperature_noise_degC=acc.float("temperature_noise_degC", 0.0, min=0.0),
        spike_rate_per_sample=acc.float("spike_rate_per_sample", 0.0, min=0.0, max=1.0),
        box=box,
        gyro_block=gyro_block,
        power=power,
        sun_direction_inertial=sun / np.linalg.norm(sun),
        gyro_bias_rad_s=gy.vector("bias_rad_s", default=[0.0, 0.0, 0.0]),
        gyro_scale_error=gy.vector("scale_error", default=[0.0, 0.0, 0.0]),
        hardware=ranges_from_table(root.table("hardware") if root.has("hardware") else None),
        source=root.source,
    )
    for t in (cm, liq, leak, hpt, gy, root):
        t.finish()
    return world


def load_world(path: str | Path | None = None, body: Body | None = None) -> World:
    """Load a sim truth file; None loads the built-in config/sloshsat_sim.toml."""
    return world_from_table(Table.load(path if path is not None else builtin_path("sloshsat_sim.toml")), body)


def check_thruster(world: World, name: str, where: str) -> Thruster:
    """The named thruster pair; unknown names raise ConfigError naming `where`."""
    if name not in world.thrusters:
        raise ConfigError(f"{where}: unknown thruster pair {name!r}; known pairs: "
                          f"{', '.join(sorted(world.thrusters))}")
    return world.thrusters[name]
