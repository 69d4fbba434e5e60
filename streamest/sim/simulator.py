"""The simulator: a scenario run through the dynamics and the sensors, streamed to a recording.

Spans of `chunk_s` seconds are integrated, sensed and written in turn, so memory stays bounded
for a 26 h mission. Chunk edges fall on packet edges (whole seconds); a manoeuvre given as a
target spin is planned from the true state at the start of the second in which it fires.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..version import __version__
from ..config.body import load_body
from ..config.tables import ConfigError
from .. import effects as fx
from ..effects import compiled
from ..model import kinematics
from ..model.error_model import TERM_KEYS
from ..model.attitude import sun_azimuth_rad
from ..model.inertia import principal_axes
from ..telemetry.frames import Event, Series
from ..telemetry.mcap_io import RecordingWriter
from . import power, propulsion, thermal
from ..model.dynamics import Dynamics
from .liquid import dynamics_params
from .propulsion import Firing
from .scenario import Pass, Scenario, check_hours, load_scenario
from . import hardware as hw
from .sensors import Accelerometers, Gyros, RandomStreams, housekeeping_values
from .world import World, check_thruster, load_world


@dataclass
class SimulationResult:
    """What a simulation wrote: the recording's path and a summary."""

    path: Path
    scenario: str
    seed: int
    frames: int
    telemetry_s: float
    wall_s: float
    firings: list[Firing] = field(default_factory=list)
    effects: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready summary."""
        return {"path": str(self.path), "scenario": self.scenario, "seed": self.seed, "frames": self.frames,
                "telemetry_s": self.telemetry_s, "wall_s": round(self.wall_s, 3),
                "realtime_factor": round(self.telemetry_s / self.wall_s, 1) if self.wall_s > 0 else None,
                "firings": len(self.firings), "effects": self.effects}


class Simulator:
    """Runs one scenario with a world (truth), extra effects and a seed, on a unit drawn per
    hardware seed (default: the seed) or the ideal unit."""

    def __init__(self, scenario: Scenario, world: World, effects: list[fx.EffectSpec] | None = None,
                 seed: int | None = None, chunk_s: float = 600.0, ideal: bool = False,
                 hardware_seed: int | None = None) -> None:
        self.scenario = scenario
        self.world = world.with_overrides(**scenario.overrides) if scenario.overrides else world
        self.body = self.world.body
        self.effects = list(effects or [])
        for spec in self.effects:
            fx.sensor_mask(spec, self.body.accel_names)  # unknown sensors fail here, before any work
        self.seed = scenario.seed if seed is None else seed
        fs = self.body.sample_rate_hz
        if abs(fs - round(fs)) > 1e-9:
            raise ConfigError(f"{self.body.source}: mss.sample_rate_hz must be a whole number of Hz "
                              f"for the simulator, got {fs}")
        self.fs = int(round(fs))
        self.fpp = self.body.frames_per_packet
        self.chunk_frames = max(1, int(chunk_s * self.fs) // self.fpp) * self.fpp
        self.principal = principal_axes(self.world.inertia_kg_m2)
        self.params = dynamics_params(self.world)
        self.const_torque = scenario.torque_N_m + self.principal.axes @ scenario.torque_principal_N_m
        self.leak_onset_s = 0.0 if scenario.hpt_initial_bar > 0 else (
            scenario.tank_openings[0].t_s if scenario.tank_openings else math.inf)
        self.S = self.body.stack("direction")  # the drawing's axes: effects' directions are relative to them
        self.R = self.body.stack("position_m")
        self.hardware = (hw.ideal(self.body, self.world.gyro_scale_error) if ideal else
                         hw.draw(self.body, self.world.hardware, self.seed if hardware_seed is None else hardware_seed))
        self.S_unit = self.hardware.sensitive_axes(self.S)
        for p in scenario.passes:
            for m in p.manoeuvres:
                if m.pair is not None:
                    check_thruster(self.world, m.pair, f"{scenario.source}: pass {p.index} manoeuvre at {m.t_s} s")

    # -- metadata ------------------------------------------------------------------------------
    def truth_metadata(self) -> dict:
        """The streamest.simulation record: scenario, seed, true parameters, effects."""
        w, b = self.world, self.body
        names = b.accel_names
        coeffs = w.eq20_coefficients
        apparent = coeffs[:, 3] + self.S @ w.leak_force_N_per_bar / b.mass_kg
        return {
            "scenario": self.scenario.name,
            "description": self.scenario.description,
            "seed": self.seed,
            "streamest_version": __version__,
            "frame": "tank axes",
            "inertia_kg_m2": w.inertia_kg_m2.tolist(),
            "principal_moments_kg_m2": self.principal.moments_kg_m2.tolist(),
            "principal_axes": self.principal.axes.tolist(),
            "effects": {s.name: s.to_dict() for s in self.effects},
            "accel_errors": {n: dict(zip(TERM_KEYS, coeffs[j].tolist())) for j, n in enumerate(names)},
            "apparent_hpt_coefficient_m_s2_per_bar": dict(zip(names, apparent.tolist())),
            "gyro_bias_rad_s": w.gyro_bias_rad_s.tolist(),
            "gyro_scale_error": self.hardware.gyro_scale_error.tolist(),
            "hardware": self.hardware.to_dict(names, b.gyro.names),
            "constant_torque_N_m": self.const_torque.tolist(),
            "passes": [{"index": p.index, "start_s": p.start_s, "end_s": p.end_s,
                        "spin_rad_s": p.spin_rad_s, "nutation_rad_s": p.nutation_rad_s}
                       for p in self.scenario.passes],
            "tank_openings": [{"t_s": o.t_s, "name": o.name, "hpt_bar": o.hpt_bar}
                              for o in self.scenario.tank_openings],
            "world": w.to_dict(),
        }

    def estimated_bytes(self) -> int:
        """About how large the recording will be: frames, housekeeping and truth (90 B per 30 Hz sample
        of 3 gyros and 6 accelerometers, measured on 2 h and 26 h passes, in proportion to the channels)."""
        frames = sum(self._pass_frames(p)[1] - self._pass_frames(p)[0] for p in self.scenario.passes)
        return int(frames * 10 * (3 + self.body.n_accel))

    # -- the run -------------------------------------------------------------------------------
    def run(self, path: str | Path, progress: Callable[[float], None] | None = None) -> SimulationResult:
        """Simulate every pass and write the recording at `path`."""
        t_wall = time.perf_counter()
        path = Path(path)
        self.rng = RandomStreams(self.seed)
        self.accels = Accelerometers(self.body, self.world, self.rng)
        self.gyros = Gyros(self.body, self.world, self.rng, self.hardware)
        # Torque effects of the rate act inside the integrator (their compiled terms); the others
        # are torques of time and telemetry (_torques).
        of_rate = [sp for sp in self.effects if sp.effect.target == "torque" and sp.effect.state_dependent]
        self.dyn = Dynamics(self.params, 1.0 / self.fs,
                            (np.array([compiled.TORQUE_KINDS.index(sp.name) for sp in of_rate], np.int64),
                             np.array([sp.value for sp in of_rate], float)))
        self.firings: list[Firing] = []
        self.frames_written = 0
        total = sum(self._pass_frames(p)[1] - self._pass_frames(p)[0] for p in self.scenario.passes)
        done = 0
        k_prev = None
        # Chunks close by size only, not by wall time: one seed gives one file, byte for byte.
        with RecordingWriter(path, packet_s=self.body.packet_s, flush_interval_s=float("inf"), atomic=True) as self.writer:
            self.writer.add_metadata("streamest.body", self.body.to_dict())
            self.writer.add_metadata("streamest.simulation", self.truth_metadata())
            for p in self.scenario.passes:
                k0, k1 = self._pass_frames(p)
                self._start_pass(p, k0, k_prev)
                pending = [m for m in p.manoeuvres]
                k = k0
                while k < k1:
                    kb = min(k1, (k // self.fpp) * self.fpp + self.chunk_frames)
                    while pending and pending[0].t_s < kb / self.fs:
                        m = pending[0]
                        k_m = max(k, int(math.floor(m.t_s * self.fs / self.fpp)) * self.fpp)
                        if k_m > k:
                            kb = k_m  # stop at the start of the manoeuvre's second, then plan it
                            break
                        self.firings.extend(self._plan(m))
                        pending.pop(0)
                    self._chunk(p, k, kb)
                    done += kb - k
                    k = kb
                    if progress:
                        progress(done / max(total, 1))
                k_prev = k1
            self.writer.add_metadata("streamest.simulation.log", {
                "firings": [{"t_s": f.t_s, "pair": f.pair, "duration_s": f.duration_s} for f in self.firings],
                "frames": self.frames_written})
        return SimulationResult(path, self.scenario.name, self.seed, self.frames_written,
                                self.frames_written / self.fs, time.perf_counter() - t_wall, self.firings,
                                {s.name: s.to_dict() for s in self.effects})

    def _pass_frames(self, p: Pass) -> tuple[int, int]:
        return int(math.ceil(p.start_s * self.fs - 1e-9)), int(math.ceil(p.end_s * self.fs - 1e-9))

    def _start_pass(self, p: Pass, k0: int, k_prev: int | None) -> None:
        if p.spin_rad_s is not None:
            ph = math.radians(p.nutation_phase_deg)
            w_p = np.array([p.nutation_rad_s * math.cos(ph), p.nutation_rad_s * math.sin(ph), p.spin_rad_s])
            self.dyn.reset(self.principal.axes @ w_p)
        elif k_prev is not None and k0 > k_prev:
            self._advance(k_prev, k0)  # the MSS was off: carry the motion through the gap
        self.accels.switch_on_reset()
        self.t_on = k0 / self.fs
        self._offset_degC = p.temperature_offset_degC
        self.pass_events = [Event(self._t_ns(np.array([k0]))[0], "mss_on", "MSS", text=f"pass {p.index}")]

    def _plan(self, m) -> list[Firing]:
        if m.spin_to_rad_s is not None:
            spin_now = float(self.principal.axes[:, 2] @ self.dyn.x[0:3])
            return propulsion.plan_spin_change(self.world, spin_now, m.spin_to_rad_s, m.t_s, self.fs)
        thr = self.world.thrusters[m.pair]
        duration = max(1, int(round(m.duration_s * self.fs))) / self.fs
        return [Firing(m.t_s, duration, m.pair, thr.torque_N_m, thr.force_N)]

    def _t_ns(self, counters: np.ndarray) -> np.ndarray:
        return (counters.astype(np.int64) * 1_000_000_000) // self.fs

    def _torques(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hpt = propulsion.hpt_bar(t, self.scenario, self.world)
        tq_thr, f_thr = propulsion.thrust(t, self.firings)
        tq_leak, f_leak = propulsion.leak(hpt, self.world)
        tau = self.const_torque + tq_thr + tq_leak
        of_time = [sp for sp in self.effects if not sp.effect.state_dependent]
        extra = fx.apply(of_time, "torque", fx.EffectContext(time_since_leak_s=(t - self.leak_onset_s)[:, None],
                                                             hpt_bar=hpt[:, None], time_s=t[:, None],
                                                             hpt_rate_bar_s=lambda: self._hpt_rate(t)[:, None],
                                                             box_temperature_degC=lambda: thermal.box_temperature(
                                                                 t, self.t_on, self._offset_degC, self.world)[:, None]),
                         self.body.accel_names, (len(t), 3))
        if extra is not None:
            tau = tau + extra
        return tau, f_thr + f_leak, hpt

    def _hpt_rate(self, t: np.ndarray) -> np.ndarray:
        """dHPT/dt of the truth, bar/s (central differences over 1 s)."""
        return 0.5 * (propulsion.hpt_bar(t + 0.5, self.scenario, self.world)
                      - propulsion.hpt_bar(t - 0.5, self.scenario, self.world))

    def _advance(self, k_a: int, k_b: int) -> None:
        for k in range(k_a, k_b, self.chunk_frames):
            t = np.arange(k, min(k_b, k + self.chunk_frames)) / self.fs
            tau_mid, _, _ = self._torques(t + 0.5 / self.fs)
            tau_node, _, _ = self._torques(t)
            self.dyn.run(tau_mid, tau_node)

    def _chunk(self, p: Pass, k_a: int, k_b: int) -> None:
        w, b = self.world, self.body
        counters = np.arange(k_a, k_b)
        t = counters / self.fs
        t_ns = self._t_ns(counters)
        tau_mid, _, _ = self._torques(t + 0.5 / self.fs)
        tau, force, hpt = self._torques(t)
        x, xd, q = self.dyn.run(tau_mid, tau)
        rate, rate_dot = x[:, 0:3], xd[:, 0:3]
        of_rate = [sp for sp in self.effects if sp.effect.state_dependent]
        tau_rate = fx.apply(of_rate, "torque", fx.EffectContext(rate_rad_s=rate), b.accel_names, rate.shape)
        tau_rate = np.zeros_like(rate) if tau_rate is None else tau_rate
        # The liquid's c.m.: quasi-static shift with the lagged |Omega|^2, plus slosh.
        w2, w2d = x[:, 5], xd[:, 5]
        w2dd = (2.0 * np.einsum("ij,ij->i", rate, rate_dot) - w2d) / w.cm_lag_s
        D2, g = w.cm_spin_shift_m_per_rad2_s2, w.slosh_cm_m_per_rad
        cm = kinematics.cm_of_spin_many(w.cm_zero_spin_m, D2, w2) + np.outer(x[:, 3], g)
        cm_dot = np.outer(w2d, D2) + np.outer(x[:, 4], g)
        cm_ddot = np.outer(w2dd, D2) + np.outer(xd[:, 4], g)
        sigma0 = force / b.mass_kg
        a_n = kinematics.readings(self.S_unit, self.R, cm, rate, rate_dot, sigma0, cm_dot, cm_ddot)
        T, T_dot = thermal.accel_temperatures(t, self.t_on, p.temperature_offset_degC, w)
        T_b = thermal.box_temperature(t, self.t_on, p.temperature_offset_degC, w)
        valves = [o.t_s for o in self.scenario.tank_openings]
        dip = power.dip_depth(t, q, valves, w)
        V = power.undipped_voltage(t, w) - dip
        col = lambda v: np.asarray(v, float)[:, None]  # noqa: E731 (per-instant signals are (N, 1))
        ctx = fx.EffectContext(
            reading_m_s2=a_n, accel_temperature_degC=T,
            accel_temperature_rate_degC_s=T_dot, box_temperature_degC=col(T_b), bus_voltage_V=col(V),
            bus_voltage_nominal_V=w.power["nominal_V"], hpt_bar=col(hpt), rate_rad_s=rate,
            time_since_leak_s=col(t - self.leak_onset_s), sensor_azimuth_rad=fx.sensor_azimuth_rad(self.R),
            time_s=col(t), hpt_rate_bar_s=lambda: col(self._hpt_rate(t)), simulation_seed=self.seed,
            accel_reference_temperature_degC=b.stack("t_ref_degC"),
            sun_azimuth_rad=lambda: col(sun_azimuth_rad(q, w.sun_direction_inertial)))
        specific_force = lambda: kinematics.specific_force(self.R, cm, rate, rate_dot, sigma0, cm_dot, cm_ddot)  # noqa: E731
        a_err = self.accels.in_flight_error(a_n, T, T_b, hpt, fx.apply(self.effects, "accel", ctx, b.accel_names,
                                                                       a_n.shape, self.S, specific_force))
        counts = self.accels.counts(a_n, a_err, T, dip, t - self.t_on)
        gyro = self.gyros.output(rate, fx.apply(self.effects, "gyro", ctx, b.accel_names, rate.shape))

        keep = np.ones(len(t), bool)
        for gap in p.gaps:
            keep &= ~((t >= gap.t_s) & (t < gap.t_s + gap.duration_s))
        names = b.accel_names
        frames = Series("MssFrames", {"t_ns": t_ns, "counter": counters.astype(np.uint32),
                                      "accel_counts": counts, "gyro_rad_s": gyro}, names).take(keep)
        hk_i = np.flatnonzero((counters % b.housekeeping_decimation == 0) & keep)
        T_g = thermal.gyro_temperature(t[hk_i], self.t_on, p.temperature_offset_degC, w)
        hk = Series("Housekeeping", {"t_ns": t_ns[hk_i], **housekeeping_values(
            T[hk_i], T_b[hk_i], hpt[hk_i], V[hk_i], dip[hk_i], T_g, w, self.rng)}, names)
        kin = Series("TruthKinematics", {"t_ns": t_ns, "rate_rad_s": rate, "rate_dot_rad_s2": rate_dot})
        s_i = np.flatnonzero(counters % self.fs == 0)
        state = Series("TruthState", {
            "t_ns": t_ns[s_i], "cm_m": cm[s_i], "attitude_wxyz": q[s_i], "torque_N_m": tau[s_i] + tau_rate[s_i],
            "damping_torque_N_m": self.dyn.damping_torque(rate[s_i]), "force_N": force[s_i],
            "hpt_bar": hpt[s_i], "spin_rad_s": rate[s_i] @ self.principal.axes[:, 2],
            "accel_nominal_m_s2": a_n[s_i], "accel_error_m_s2": a_err[s_i],
            "gyro_bias_rad_s": np.broadcast_to(w.gyro_bias_rad_s, (len(s_i), 3))}, names)
        t0, t1 = t[0], t[-1] + 1.0 / self.fs
        events = [e for e in self.pass_events if t0 <= e.t_s < t1]
        events += [Event(int(round(f.t_s * 1e9)), "thruster", f.pair, duration_s=f.duration_s)
                   for f in self.firings if t0 <= f.t_s < t1]
        events += [Event(int(round(o.t_s * 1e9)), "tank_open", o.name, value=o.hpt_bar)
                   for o in self.scenario.tank_openings if t0 <= o.t_s < t1]
        self.writer.write_span({"/mss/housekeeping": hk, "/mss/frames": frames, "/truth/kinematics": kin,
                                "/truth/state": state}, events)
        self.frames_written += len(frames)


def build(scenario: str | Path = "steady", *, hours: float | None = None, seed: int | None = None,
          effects: Iterable[str | fx.EffectSpec] = (), body: str | Path | None = None,
          world: str | Path | None = None, allow_extreme: bool = False, ideal: bool = False,
          hardware_seed: int | None = None) -> Simulator:
    """A simulator of a scenario (built-in name or TOML path), truncated to `hours`, with extra
    effects ("NAME[:SENSOR][=VALUE]"), overrides of the body and world files, and the unit: drawn
    per hardware seed (default: the seed), or the ideal unit."""
    check_hours(hours)
    sc = load_scenario(scenario)
    if hours is not None:
        sc = sc.truncated(hours)
    b = load_body(body) if body is not None else None
    w = load_world(world if world is not None else sc.world_path, body=b)
    specs = [fx.check_spec(e, allow_extreme) if isinstance(e, fx.EffectSpec) else fx.parse_spec(e, allow_extreme)
             for e in effects]
    return Simulator(sc, w, specs, seed=seed, ideal=ideal, hardware_seed=hardware_seed)
