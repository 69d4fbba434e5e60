"""The model file: the state layout, declared once in a table (as PX4's EKF2 does), and the tuning.

Every block has a name, a size (an int, or "M" for one element per accelerometer), a unit and a
frame. The filter, its models, the outputs and the truth check all index the state through this
table; a model file (config/filter.toml) says which blocks are in the state, which effects
(streamest/effects/) it carries, and their tuning. Both estimators read model files through
this module; neither owns it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..config.builtin import builtin_path
from ..config.tables import Table
from ..model.error_model import DIP_TERM, TERMS
from ..model.sensor_output import SWITCH_ON_S


@dataclass(frozen=True)
class Block:
    """One block of the state vector: its name, size (an int, or "M": one per accelerometer), unit,
    frame, meaning, the field of the kernel's Index that holds its start (ekf/models.Index, generated
    from this table), and how its elements are named: "xyz" (tank or gyro axes), "sensors" (one per
    accelerometer), a tuple of names, or "index" ([0], [1], ...)."""

    name: str
    size: int | str
    unit: str
    frame: str
    doc: str
    kernel: str = ""
    elements: str | tuple[str, ...] = "index"

    def element_names(self, accel_names: tuple[str, ...], k: int) -> list[str]:
        """The state's names of this block's k elements."""
        if self.elements == "xyz":
            return [f"{self.name}[{c}]" for c in "xyz"[:k]]
        if self.elements == "sensors":
            return [f"{self.name}.{n}" for n in accel_names]
        if isinstance(self.elements, tuple):
            return [f"{self.name}.{n}" for n in self.elements]
        return [f"{self.name}[{j}]" for j in range(k)]

    @property
    def keyed(self) -> bool:
        """Whether its elements are named (a summary lists them by name) rather than indexed."""
        return self.elements == "sensors" or isinstance(self.elements, tuple)


BLOCKS: tuple[Block, ...] = (
    Block("rate_rad_s", 3, "rad/s", "tank axes", "body rate Omega", "rate", "xyz"),
    Block("torque_N_m", 3, "N m", "tank axes", "external torque (leak, damping, unmodelled), random walk", "tau", "xyz"),
    Block("nutation_damping_per_s", 1, "1/s", "principal axes",
          "the liquid's damping of the transverse rates, torque -k Q diag(A, B, 0) Q^T Omega", "damp"),
    Block("cm_m", 3, "m", "tank axes", "system c.m. d_C, random walk", "cm", "xyz"),
    Block("accel_bias_m_s2", "M", "m/s^2", "sensor axis", "accelerometer bias (Eq. 20's D_b and slow terms)", "bias",
          "sensors"),
    Block("accel_scale", "M", "1", "sensor axis", "accelerometer scale-factor error (Eq. 20's D_sigma)", "scale",
          "sensors"),
    Block("inertia_ratios", 2, "1", "principal axes", "A/C and B/C (C fixed from the preflight value)", "ratio",
          ("A_over_C", "B_over_C")),
    Block("inertia_axes_rad", 3, "rad", "prior principal axes", "small rotation of the principal axes from the prior",
          "axes", "xyz"),
    Block("gyro_bias_rad_s", 3, "rad/s", "gyro axes", "gyro bias", "gbias", "xyz"),
    Block("rotor_momentum_kg_m2", 3, "kg m^2", "tank axes",
          "an internal rotor's J_r times its spin axis: h = k w, w the speed channel of [rotor]", "rot", "xyz"),
    Block("cm_spin_shift_m_per_rad2_s2", 3, "m/(rad/s)^2", "tank axes",
          "the liquid's shift of the c.m. with the spin (Fig. 7): d_C = cm_m + shift |Omega|^2", "cmspin", "xyz"),
)
BLOCK_NAMES = tuple(b.name for b in BLOCKS)


@dataclass(frozen=True)
class StateLayout:
    """Which blocks are in the state and where: slices into x, element names, tuning."""

    blocks: tuple[Block, ...]
    slices: dict[str, slice]  # linear error terms are blocks "accel_term.<name>", term-major after the table's
    names: tuple[str, ...]
    initial_sigma: np.ndarray  # (n,)
    process_noise_density: np.ndarray  # (n,) sigma per sqrt(s) of the random walk of each element

    @property
    def n(self) -> int:
        """State dimension."""
        return len(self.names)

    def has(self, name: str) -> bool:
        """Whether the block is in the state."""
        return name in self.slices

    state_terms: tuple[str, ...] = ()  # effects the measurement or process model carries through the kernel's Terms
    torque_terms: tuple[str, ...] = ()  # torque effects whose coefficient is in the state (one each)

    @property
    def accel_terms(self) -> tuple[str, ...]:
        """The linear telemetry error terms in the state, in order (their blocks are contiguous)."""
        return tuple(b.name.split(".", 1)[1] for b in self.blocks
                     if b.name.startswith("accel_term.") and b.name.split(".", 1)[1] not in self.state_terms)

    def index(self, name: str) -> int:
        """Start index of a block, -1 when it is not in the state (for compiled kernels)."""
        return self.slices[name].start if name in self.slices else -1


def _size(b: Block, body: Body) -> int:
    return body.n_accel if b.size == "M" else int(b.size)


@dataclass(frozen=True)
class Rotor:
    """An internal rotor whose speed an auxiliary channel carries: momentum h = J_r w_r axis (Eqs. 2-4's h)."""

    channel: str  # the auxiliary channel of its speed relative to the body, rad/s
    axis: np.ndarray | None  # unit spin axis, body (tank) axes; None: estimated (rotor_momentum_kg_m2)
    inertia_kg_m2: float | None  # J_r about its axis; None: estimated


@dataclass(frozen=True)
class FilterModel:
    """A model file: the state layout and the filter's tuning."""

    layout: StateLayout
    manoeuvre_rate_density: float  # rad/s^2/sqrt(Hz), added during firings and the settling after
    manoeuvre_torque_density: float  # N m/sqrt(s)
    manoeuvre_cm_density: float  # m/sqrt(s): the liquid's c.m. follows the new spin (Fig. 7)
    settle_s: float
    gate_chi2: float
    average_frames: int  # the filter updates with means of this many frames
    source: str
    use_accelerometers: bool = True  # False: the gyros alone (to measure what the accelerometer array adds)
    acquire_s: float = 0.0  # inertia acquisition (ekf/acquisition.py) after this much quiet gyro data; 0: off
    acquire_ratio_sigma: float = 3e-3
    acquire_axes_sigma_rad: tuple = (3e-3, 3e-3, 0.15)
    switch_on_s: float = 500.0  # accelerometers withheld this long after a switch-on or a pass's first frame
    noise_from_data: bool = False  # measurement noise measured on the replay window (ekf/noise.py), not the body's
    rotor: Rotor | None = None
    # Torque effects of the registry with known coefficients ([known_torque]: name = value, in the
    # effect's unit), e.g. what the diagnosis found: the torque state drifts by them (ekf/replay.py).
    known_torque: tuple[tuple[str, float], ...] = ()


def load_model(body: Body, path: str | Path | None = None) -> FilterModel:
    """A model file (None: the one the body names, else config/filter.toml) for a body: layout and tuning."""
    t = Table.load(path if path is not None else (body.model_file or builtin_path("filter.toml")))
    man, meas = t.table("manoeuvre"), t.table("measurement")
    acq = t.table("acquisition", {})
    layout = _layout(t, body)
    out = FilterModel(layout, man.float("rate_rad_s", min=0.0), man.float("torque_N_m", min=0.0),
                      man.float("cm_m", 0.0, min=0.0),
                      man.float("settle_s", 600.0, min=0.0), meas.float("gate_chi2", 25.0, positive=True),
                      meas.int("average_frames", 10, min=1), t.source, meas.bool("accelerometers", True),
                      acq.float("seconds", 0.0, min=0.0), acq.float("ratio_sigma", 3e-3, positive=True),
                      tuple(_per_element(acq, "axes_sigma_rad", 3)) if acq.has("axes_sigma_rad") else (3e-3, 3e-3, 0.15),
                      meas.float("switch_on_s", SWITCH_ON_S, min=0.0),
                      meas.str("noise", "body", choices=("body", "from_data")) == "from_data",
                      _rotor(t, layout), _known_torque(t, layout))
    for tb in (man, meas, acq, t):
        tb.finish()
    return out


def _known_torque(t: Table, layout: StateLayout) -> tuple[tuple[str, float], ...]:
    kt = t.table("known_torque", {})
    out = []
    for name in kt.data:
        if name not in fx.REGISTRY or fx.get(name).target != "torque":
            known = [e.name for e in fx.REGISTRY.values() if e.target == "torque"]
            raise kt.error(name, f"not a torque effect of the registry; known: {', '.join(known)}")
        if name in layout.torque_terms:
            raise kt.error(name, "also in [state] torque_terms: a torque effect is either known or estimated, not both")
        if fx.get(name).state_dependent:
            raise kt.error(name, "a torque of the state drifts with it, not with time: declare it in [state] "
                                 "torque_terms (its coefficient estimated) instead")
        out.append((name, kt.float(name)))
    if out and not layout.has("torque_N_m"):
        raise kt.error(out[0][0], "a known torque drift needs torque_N_m in the state's blocks")
    kt.finish()
    return tuple(out)


def _rotor(t: Table, layout: StateLayout) -> Rotor | None:
    estimated = layout.has("rotor_momentum_kg_m2")
    if not t.has("rotor"):
        if estimated:
            raise t.table("state").error("blocks", "rotor_momentum_kg_m2 needs a [rotor] table naming its speed channel")
        return None
    r = t.table("rotor")
    if estimated:
        for key in ("axis", "inertia_kg_m2"):
            if r.has(key):
                raise r.error(key, "the state estimates the rotor's momentum (rotor_momentum_kg_m2): "
                                   "give it as a prior there, not here")
        out = Rotor(r.str("channel"), None, None)
    else:
        out = Rotor(r.str("channel"), r.unit_vector("axis"), r.float("inertia_kg_m2", positive=True))
    r.finish()
    return out


def load_layout(body: Body, path: str | Path | None = None) -> StateLayout:
    """The state layout of a model file (None: the body's, else config/filter.toml)."""
    return load_model(body, path).layout


def _per_element(tb: Table, name: str, k: int) -> list[float]:
    """A prior sigma for each of a block's k elements: one number for all, or a list of k."""
    if isinstance(tb.raw(name), list):
        v = tb.vector(name, k)
        if np.any(v <= 0):
            raise tb.error(name, f"every sigma must be > 0, got {v.tolist()}")
        return v.tolist()
    return [tb.float(name, positive=True)] * k


def _noise_per_element(tb: Table, name: str, k: int) -> list[float]:
    """A random-walk density for each of a block's k elements: one number for all (default 0), or a
    list of k (the diagnosis' random-walk proposal for one sensor's bias)."""
    if isinstance(tb.raw(name, None), list):
        v = tb.vector(name, k)
        if np.any(v < 0):
            raise tb.error(name, f"every density must be >= 0, got {v.tolist()}")
        return v.tolist()
    return [tb.float(name, 0.0, min=0.0)] * k


def _layout(t: Table, body: Body) -> StateLayout:
    st = t.table("state")
    chosen = st.strings("blocks")
    terms = st.strings("accel_terms", [])
    unknown = [c for c in chosen if c not in BLOCK_NAMES]
    if unknown:
        raise st.error("blocks", f"unknown block(s) {', '.join(unknown)}; known: {', '.join(BLOCK_NAMES)}")
    for required in ("rate_rad_s",):
        if required not in chosen:
            raise st.error("blocks", f"{required} must be in the state")
    sig, q = t.table("initial_sigma"), t.table("process_noise_density")
    blocks, slices, names, s0, qd = [], {}, [], [], []
    i = 0
    for b in BLOCKS:  # table order, whatever the file's order
        if b.name not in chosen:
            continue
        k = _size(b, body)
        blocks.append(b)
        slices[b.name] = slice(i, i + k)
        names += b.element_names(tuple(body.accel_names), k)
        s0 += _per_element(sig, b.name, k)
        qd += _noise_per_element(q, b.name, k)
        i += k
    known_terms = {tt.key: tt.unit for tt in TERMS if tt.key not in ("bias", "scale")}
    known_terms.update({e.name: e.unit for e in fx.REGISTRY.values() if e.target == "accel"})
    known_terms[DIP_TERM] = "m/s^2/V"
    gyro_terms = st.strings("gyro_terms", [])
    known_gyro = {e.name: e.unit for e in fx.of_target("gyro", state_dependent=True)}
    torque_terms = st.strings("torque_terms", [])
    known_torque = {e.name: e.unit for e in fx.of_target("torque")}
    for name, known, key, target in ((terms, known_terms, "accel_terms", "accel"),
                                     (gyro_terms, known_gyro, "gyro_terms", "gyro"),
                                     (torque_terms, known_torque, "torque_terms", "torque")):
        for term in name:
            if fx.traced.is_traced(term) and target != "gyro":  # a traced term (effects/traced.py)
                try:
                    e = fx.get(term)
                except ValueError as exc:
                    raise st.error(key, str(exc)) from None
                if e.target != target:
                    raise st.error(key, f"{term!r} is a {e.target} term, not one of {key}")
                known[term] = e.unit
            elif term not in known:
                raise st.error(key, f"unknown term {term!r}; known: {', '.join(sorted(known))}")
    term_sigma = sig.float("accel_terms", 1e-5, positive=True)

    def prior(term: str) -> float:
        # A term's own key, else: Eq. 20's terms and the dip share accel_terms, a registry effect
        # gets 10x its realistic magnitude.
        default = 10.0 * abs(fx.get(term).default) if term in fx.REGISTRY else term_sigma
        return sig.float(term, default, positive=True)

    # Telemetry terms first (contiguous, one regressor array), then the state-dependent effects.
    stateful = [tm for tm in terms if tm in fx.REGISTRY and fx.get(tm).state_dependent] + list(gyro_terms)
    ordered = ([(tm, "accel") for tm in terms if tm not in stateful] + [(tm, fx.get(tm).target) for tm in stateful]
               + [(tm, "torque") for tm in torque_terms])
    for term, target in ordered:
        k = {"accel": body.n_accel, "gyro": 3, "torque": 1}[target]
        unit = {**known_terms, **known_gyro, **known_torque}[term]
        frame = {"accel": "sensor axis", "gyro": "gyro axes", "torque": "tank axes (the effect's term)"}[target]
        b = Block(f"{target}_term.{term}", "M" if target == "accel" else k, unit, frame,
                  f"coefficient of {term} (Eq. 20 / effect)")
        blocks.append(b)
        slices[b.name] = slice(i, i + k)
        names += ([f"{b.name}.{n}" for n in (body.accel_names if target == "accel" else fx.GYRO_AXES)]
                  if target != "torque" else [b.name])
        s0 += [prior(term)] * k
        qd += [0.0] * k
        i += k
    # A prior for a known term the state does not carry is harmless (a model file may switch terms
    # off and keep their tuning); an unknown key is still a typo.
    for term in list(known_terms) + list(known_gyro) + list(known_torque):
        if sig.has(term):
            sig.float(term, positive=True)
    for b in BLOCKS:  # likewise the tuning of a block the state does not carry (a diagnosis may add it)
        if b.name not in chosen:
            if sig.has(b.name):
                _per_element(sig, b.name, _size(b, body))
            if q.has(b.name):
                _noise_per_element(q, b.name, _size(b, body))
    for tb in (sig, q, st):
        tb.finish()
    return StateLayout(tuple(blocks), slices, tuple(names), np.array(s0), np.array(qd), tuple(stateful),
                       tuple(torque_terms))


BUILTIN_MODELS = ("filter.toml", "filter_tumbling.toml")  # each fits the bodies that name it (body.filter_model)


def check_fits(recorded: Body, body: Body, model_path: str | Path | None, recording: str | Path) -> None:
    """Refuse a body or a built-in model of another kind than the body the recording was made with.

    A body of another kind (other accelerometers, a rotor or none) gives meaningless estimates with
    exit 0 (a tumbling log through the Sloshsat model: gyro NIS about 500). A model file of the
    user's own is taken as given: only the built-in ones say which bodies they are for."""
    def kind(b: Body) -> str:
        return f"accelerometers {','.join(b.accel_names)}" + (f", rotor {','.join(b.rotors)}" if b.rotors else "")

    if kind(body) != kind(recorded):
        raise ValueError(f"{recording}: recorded from {recorded.name!r} ({kind(recorded)}); the body given "
                         f"({body.source or body.name}: {kind(body)}) is another kind of body; leave out --body, "
                         "or give a body with the recording's sensors")
    if model_path is None:
        return
    p = Path(model_path)
    own = Path(recorded.model_file or builtin_path("filter.toml")).resolve()
    for name in BUILTIN_MODELS:
        b = builtin_path(name).resolve()
        if p.resolve() == b and b != own:
            raise ValueError(f"{recording}: --model {model_path} is the built-in model of another kind of body; "
                             f"this recording was made with {recorded.name!r}, whose model is {own.name}: leave "
                             "out --model, or give a model written for this body")
