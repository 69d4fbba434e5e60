"""The body description: mass properties and the MSS (any number of single-axis accelerometers).

Loaded from a TOML file (config/sloshsat.toml is the default body) into typed, validated objects.
All vectors are in the body's reference frame (for Sloshsat: tank axes). A recording carries the
same description as JSON (metadata `streamest.body`), so a recording is self-describing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .builtin import builtin_path
from .tables import ConfigError, Table


@dataclass(frozen=True)
class Accelerometer:
    """One single-axis accelerometer: geometry, factory calibration (Eq. 1), range and noise."""

    name: str
    position_m: np.ndarray  # seismic point, body axes
    direction: np.ndarray  # unit sensitive direction, body axes
    bias_poly_m_s2: np.ndarray  # b4(T), 5 coefficients in (T - t_ref), lowest order first
    scale_poly: np.ndarray  # SF4(T), 5 coefficients
    t_ref_degC: float
    counts_to_m_s2: float
    counts_limit: int
    range_m_s2: float
    noise_m_s2: float
    lowpass_hz: float
    lowpass_order: int
    model: str = ""


@dataclass(frozen=True)
class RotorChannel:
    """An internal rotor's speed channel ([body.rotor.<channel>]): what the hardware states of it."""

    speed_lag_rad: float = 0.0  # the channel reads the speed this much of the rotor's turn late (preprocess/rotor_speed)
    first_reading_rad_s: float = 0.0  # the channel's nominal first reading after a start (before it, 0 while turning)


@dataclass(frozen=True)
class Gyro:
    """The rate gyros: names, sensitive axes (rows, body axes), noise and range."""

    names: tuple[str, ...]
    axes: np.ndarray
    noise_rad_s: float
    range_rad_s: float
    model: str = ""


@dataclass(frozen=True)
class Body:
    """A body with its MSS, as the ground segment knows it (nominal, not truth)."""

    name: str
    mass_kg: float
    inertia_kg_m2: np.ndarray
    cm_predicted_m: np.ndarray
    preflight_inertia_kg_m2: np.ndarray
    preflight_major_moment_kg_m2: float
    sample_rate_hz: float
    housekeeping_rate_hz: float
    packet_s: float
    accelerometers: tuple[Accelerometer, ...]
    gyro: Gyro
    geometry_assumed: bool = False
    liquid_mass_kg: float = 0.0
    source: str = ""
    extra: dict = field(default_factory=dict)
    filter_model: str = ""  # the EKF/batch model that fits this body: a built-in name or a file; "" = filter.toml
    bus_nominal_V: float = 28.0  # the bus voltage the MSS is calibrated at ([mss] bus_nominal_V)
    rotors: dict = field(default_factory=dict)  # auxiliary channel -> RotorChannel: an internal rotor's speed

    @property
    def model_file(self) -> Path | None:
        """The model file `filter_model` names (None: the built-in config/filter.toml)."""
        if not self.filter_model:
            return None
        p = Path(self.filter_model)
        if not p.is_absolute() and builtin_path(self.filter_model).is_file():
            return builtin_path(self.filter_model)
        if not p.is_file():
            raise ConfigError(f"{self.source or self.name}: body.filter_model {self.filter_model!r} is neither a "
                              "built-in model (config/) nor a file; give --model")
        return p

    # -- convenient columnar views ----------------------------------------------------------
    @property
    def accel_names(self) -> tuple[str, ...]:
        """Accelerometer names in body order."""
        return tuple(a.name for a in self.accelerometers)

    @property
    def n_accel(self) -> int:
        """Number of accelerometers."""
        return len(self.accelerometers)

    def stack(self, attr: str) -> np.ndarray:
        """Stack one accelerometer attribute over the array, e.g. stack('position_m') -> (M, 3)."""
        return np.array([getattr(a, attr) for a in self.accelerometers], dtype=float)

    def accel_index(self, name: str) -> int:
        """Index of the accelerometer called `name`; unknown names raise ConfigError."""
        try:
            return self.accel_names.index(name)
        except ValueError:
            raise ConfigError(f"{self.source or self.name}: unknown accelerometer {name!r}; "
                              f"the body has {', '.join(self.accel_names)}") from None

    @property
    def frames_per_packet(self) -> int:
        """30 Hz samples per telemetry packet."""
        return max(1, int(round(self.packet_s * self.sample_rate_hz)))

    @property
    def housekeeping_decimation(self) -> int:
        """Frames per housekeeping sample (30 Hz / 3 Hz = 10)."""
        return max(1, int(round(self.sample_rate_hz / self.housekeeping_rate_hz)))

    def to_dict(self) -> dict:
        """A JSON-ready description that `body_from_dict` reads back."""
        def acc(a: Accelerometer) -> dict:
            return {"name": a.name, "position_m": a.position_m.tolist(), "direction": a.direction.tolist(),
                    "bias_poly_m_s2": a.bias_poly_m_s2.tolist(), "scale_poly": a.scale_poly.tolist(),
                    "t_ref_degC": a.t_ref_degC, "counts_to_m_s2": a.counts_to_m_s2,
                    "counts_limit": a.counts_limit, "range_m_s2": a.range_m_s2,
                    "noise_m_s2": a.noise_m_s2, "lowpass_hz": a.lowpass_hz,
                    "lowpass_order": a.lowpass_order, "model": a.model}
        return {
            "body": {"name": self.name, "mass_kg": self.mass_kg, "liquid_mass_kg": self.liquid_mass_kg,
                     "inertia_kg_m2": self.inertia_kg_m2.tolist(),
                     "cm_predicted_m": self.cm_predicted_m.tolist(),
                     "preflight": {"inertia_kg_m2": self.preflight_inertia_kg_m2.tolist(),
                                   "major_moment_kg_m2": self.preflight_major_moment_kg_m2},
                     **({"filter_model": self.filter_model} if self.filter_model else {}),
                     **({"rotor": {c: vars(r) for c, r in self.rotors.items()}} if self.rotors else {}),
                     **self.extra},
            "mss": {"sample_rate_hz": self.sample_rate_hz,
                    "housekeeping_rate_hz": self.housekeeping_rate_hz, "packet_s": self.packet_s,
                    "bus_nominal_V": self.bus_nominal_V,
                    "geometry_assumed": self.geometry_assumed,
                    "accelerometer": [acc(a) for a in self.accelerometers],
                    "gyro": {"names": list(self.gyro.names), "axes": self.gyro.axes.tolist(),
                             "noise_rad_s": self.gyro.noise_rad_s, "range_rad_s": self.gyro.range_rad_s,
                             "model": self.gyro.model}},
        }

    def to_json(self) -> str:
        """The description as a JSON string."""
        return json.dumps(self.to_dict())


_ACCEL_KEYS = ("range_m_s2", "counts_to_m_s2", "counts_limit", "noise_m_s2", "lowpass_hz",
               "lowpass_order", "t_ref_degC", "model")


def _accelerometer(t: Table, defaults: Table) -> Accelerometer:
    def pick(key: str) -> Table:
        return t if t.has(key) else defaults

    name = t.str("name")
    if not name or any(c.isspace() for c in name):
        raise t.error("name", f"must be a non-empty name without spaces, got {name!r}")
    acc = Accelerometer(
        name=name,
        position_m=t.vector("position_m"),
        direction=t.unit_vector("direction"),
        bias_poly_m_s2=t.array("bias_poly_m_s2", (5,), default=[0.0] * 5),
        scale_poly=t.array("scale_poly", (5,), default=[1.0, 0.0, 0.0, 0.0, 0.0]),
        t_ref_degC=pick("t_ref_degC").float("t_ref_degC", 20.0),
        counts_to_m_s2=pick("counts_to_m_s2").float("counts_to_m_s2", positive=True),
        counts_limit=pick("counts_limit").int("counts_limit", min=1),
        range_m_s2=pick("range_m_s2").float("range_m_s2", positive=True),
        noise_m_s2=pick("noise_m_s2").float("noise_m_s2", min=0.0),
        lowpass_hz=pick("lowpass_hz").float("lowpass_hz", positive=True),
        lowpass_order=pick("lowpass_order").int("lowpass_order", 2, min=1, max=8),
        model=pick("model").str("model", ""),
    )
    if acc.scale_poly[0] <= 0:
        raise t.error("scale_poly", "the constant scale factor must be > 0")
    t.finish()
    return acc


def _check_inertia(t: Table, key: str) -> np.ndarray:
    J = t.array(key, (3, 3))
    if not np.allclose(J, J.T, atol=1e-9):
        raise t.error(key, "inertia tensor must be symmetric")
    if np.linalg.eigvalsh(J)[0] <= 0:
        raise t.error(key, "inertia tensor must be positive definite")
    return J


def _filter_model(b: Table, source: str) -> str:
    """[body] filter_model as stored: a built-in name as it is, a file relative to the body file made
    absolute (checked when the body is a file; a recording's body is checked where it is used)."""
    fm = b.str("filter_model", "")
    if not fm or (not Path(fm).is_absolute() and builtin_path(fm).is_file()):
        return fm
    p = Path(fm)
    if Path(source).is_file():
        p = p if p.is_absolute() else Path(source).parent / p
        if not p.is_file():
            raise b.error("filter_model", f"{fm!r} is neither a built-in model (config/) nor a file")
    return str(p.resolve()) if p.is_file() else fm


def _rotors(b: Table) -> dict:
    """[body.rotor.<channel>]: an internal rotor's speed channel, per auxiliary channel name."""
    rotors, out = b.table("rotor", {}), {}
    for name in list(rotors.data):
        t = rotors.table(name)
        out[name] = RotorChannel(t.float("speed_lag_rad", 0.0, min=0.0), t.float("first_reading_rad_s", 0.0, min=0.0))
        if out[name].speed_lag_rad > 0 and out[name].first_reading_rad_s <= 0:
            raise t.error("first_reading_rad_s", "a channel with speed_lag_rad needs its first reading (> 0): "
                                                 "the lag at a speed it cannot read")
        t.finish()
    rotors.finish()
    return out


def body_from_table(root: Table) -> Body:
    """Build a Body from a parsed TOML (or JSON) table, validating every key."""
    b = root.table("body")
    pre = b.table("preflight", {})
    mss = root.table("mss")
    rate = mss.float("sample_rate_hz", positive=True)
    hk_rate = mss.float("housekeeping_rate_hz", positive=True)
    if hk_rate > rate:
        raise mss.error("housekeeping_rate_hz", "cannot exceed sample_rate_hz")
    defaults = mss.table("accelerometer_defaults", {})
    accs = tuple(_accelerometer(t, defaults) for t in mss.tables("accelerometer"))
    if not accs:
        raise mss.error("accelerometer", "at least one accelerometer is needed")
    names = [a.name for a in accs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise mss.error("accelerometer", f"duplicate accelerometer name {dup[0]!r}")
    g = mss.table("gyro")
    gyro_names = tuple(g.strings("names", ["GX", "GY", "GZ"]))
    axes = g.array("axes", (len(gyro_names), 3))
    bad = np.abs(np.linalg.norm(axes, axis=1) - 1.0) > 1e-6
    if bad.any():
        raise g.error("axes", f"row {int(np.argmax(bad))} is not a unit vector")
    gyro = Gyro(gyro_names, axes, g.float("noise_rad_s", min=0.0), g.float("range_rad_s", positive=True),
                g.str("model", ""))
    g.finish()
    for key in _ACCEL_KEYS:
        defaults.raw(key, None)
    defaults.finish()
    inertia = _check_inertia(b, "inertia_kg_m2")
    body = Body(
        name=b.str("name"),
        mass_kg=b.float("mass_kg", positive=True),
        inertia_kg_m2=inertia,
        cm_predicted_m=b.vector("cm_predicted_m", default=[0.0, 0.0, 0.0]),
        preflight_inertia_kg_m2=_check_inertia(pre, "inertia_kg_m2") if pre.has("inertia_kg_m2") else inertia,
        preflight_major_moment_kg_m2=pre.float("major_moment_kg_m2", float(np.linalg.eigvalsh(inertia)[-1]),
                                               positive=True),
        sample_rate_hz=rate,
        housekeeping_rate_hz=hk_rate,
        bus_nominal_V=mss.float("bus_nominal_V", 28.0, positive=True),
        packet_s=mss.float("packet_s", 1.0, positive=True),
        accelerometers=accs,
        gyro=gyro,
        geometry_assumed=mss.bool("geometry_assumed", False),
        liquid_mass_kg=b.float("liquid_mass_kg", 0.0, min=0.0),
        source=root.source,
        extra={k: b.raw(k) for k in ("tank_volume_l",) if b.has(k)},
        filter_model=_filter_model(b, root.source),
        rotors=_rotors(b),
    )
    mss.raw("origin_OM_m", None)
    pre.finish()
    b.finish()
    mss.finish()
    return body


def load_body(path: str | Path | None = None) -> Body:
    """Load a body TOML file; None loads the built-in Sloshsat (config/sloshsat.toml)."""
    return body_from_table(Table.load(path if path is not None else builtin_path("sloshsat.toml")))


def body_from_dict(data: dict, source: str = "recording metadata streamest.body") -> Body:
    """Rebuild a Body from `Body.to_dict()` output (e.g. a recording's metadata)."""
    return body_from_table(Table(data, source))
