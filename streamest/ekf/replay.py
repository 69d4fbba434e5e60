"""Replay a recording through the EKF, span by span, causally (no look-ahead).

Causal preprocessing: Eq. 1 with the latest housekeeping temperature (zero-order hold),
saturated samples withheld, spikes left to the innovation gate; the linear error terms'
regressors (temperatures, HPT, bus voltage) from the latest housekeeping sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import effects as fx
from ..config.body import Body
from ..model import error_model
from ..model.inertia import principal_axes
from ..model.kinematics import readings
from ..model.sensor_output import lowpass_noise_gain
from ..preprocess import convert, dips, hk_dynamics
from ..preprocess.blocks import BlockBuilder, lag_frames, row_width
from ..preprocess.free_flight import recording_window_s
from ..preprocess.leak_onset import leak_onset_s
from ..preprocess.pipeline import RESTART_GAP_S
from ..preprocess.rotor_speed import channel_speed_rad_s
from ..spec.model_file import FilterModel, load_model
from ..telemetry.frames import Series, Telemetry
from ..telemetry.mcap_io import Recording
from . import acquisition, filter as kf, kernel_inputs, smoother
from .noise import block_mean_noise


@dataclass
class EkfRun:
    """The filter's state between spans, and what it has recorded."""

    model: FilterModel
    body: Body
    x: np.ndarray
    P: np.ndarray
    t_last: float = np.nan
    stats: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))
    trace_t: list = field(default_factory=list)
    trace_x: list = field(default_factory=list)
    trace_sig: list = field(default_factory=list)
    frames: int = 0
    trace_stats: list = field(default_factory=list)  # cumulative (filter.OUT_STATS, sensors) counters at each output sample
    restarts: int = 0  # new passes after long gaps
    calls: smoother.Calls | None = None  # with replay(smooth=True): the filter's calls, for the smoother to re-run
    smoothed: object = None  # smoother.Smoothed after replay(smooth=True)
    acquisition: acquisition.Acquisition = field(default_factory=acquisition.Acquisition)
    pending: Telemetry | None = None  # the previous span's tail, held back until the next span (or finish)
    before_afresh: tuple | None = None  # (x, P) just before replay(afresh_at=...) restarted a block
    noise_var: tuple | None = None  # measured (accel (M,), gyro (3,)) variances of one update (ekf/noise.py)
    rotor_last: tuple | None = None  # (t_s, rotor speed) of the last block, for w' across spans
    leak_onset_s: float = np.nan  # when the leak began (preprocess/leak_onset.py); nan: not yet known
    known_torque_last_s: float = np.nan  # the last block's time, for the known torque drift across spans
    window_s: tuple | None = None  # the window filtered (given, or the recording's free flight)
    blocks: BlockBuilder | None = None  # the causal block builder (preprocess/blocks.py), made from model and body

    def __post_init__(self) -> None:
        if self.blocks is None:
            L = self.model.layout
            dyn = any(fx.traced.is_traced(t) and "housekeeping_dynamics" in fx.get(t).signals
                      for t in (*L.accel_terms, *L.torque_terms))
            self.blocks = BlockBuilder(self.body, self.model.average_frames, self.model.switch_on_s,
                                       self.model.settle_s, self.model.use_accelerometers,
                                       dynamics=hk_dynamics.HkDynamics() if dyn else None)

    @property
    def duplicates(self) -> int:
        """Frames dropped as duplicated or out of order."""
        return self.blocks.duplicates


def initial_state(model: FilterModel, body: Body, first_rate_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The prior: the first second's gyro rate, the predicted c.m., the preflight inertia, zeros."""
    L = model.layout
    x = np.zeros(L.n)
    x[L.slices["rate_rad_s"]] = first_rate_rad_s
    if L.has("cm_m"):
        x[L.slices["cm_m"]] = body.cm_predicted_m
    p = principal_axes(body.preflight_inertia_kg_m2)
    if L.has("inertia_ratios"):
        x[L.slices["inertia_ratios"]] = p.moments_kg_m2[:2] / body.preflight_major_moment_kg_m2
    return x, np.diag(L.initial_sigma ** 2)


def telemetry_context(rows: np.ndarray, m: int, body: Body,
                      sun_azimuth: Callable[[], np.ndarray] | None = None,
                      time_since_leak_s: np.ndarray | None = None, t_s: np.ndarray | None = None,
                      gyro_rad_s: np.ndarray | None = None) -> fx.EffectContext:
    """The effects' telemetry signals (effects/base.py) from housekeeping rows (preprocess/blocks.py:
    [T (M), T_b, HPT, V, dip, dT/dt (M), dynamics]), the sun's azimuth (N,) from revolution_phase, the
    time since the leak, and the blocks' times and gyro rates (and Eq. 16's reading at them), where a term asks for them.

    Only what the EKF has before the update: a term that needs the predicted reading or the
    specific force is carried by the kernel (Terms), not regressed here."""
    col = lambda v: np.asarray(v, float)[:, None]  # noqa: E731 (per-instant signals are (N, 1) columns)
    extra = {}
    if sun_azimuth is not None:
        extra["sun_azimuth_rad"] = lambda: col(sun_azimuth())
    if time_since_leak_s is not None:
        extra["time_since_leak_s"] = col(time_since_leak_s)
    if t_s is not None:
        extra["time_s"] = col(t_s)
    if gyro_rad_s is not None:
        rate = lambda: np.asarray(gyro_rad_s, float) @ np.linalg.pinv(body.gyro.axes).T  # noqa: E731
        extra["measured_rate_rad_s"] = rate
        # Eq. 16 at the measured rate and the predicted c.m.: the accelerometers' own samples would
        # bring their noise into the regressor, which then fits part of the innovation it is tested on
        # (a reading term came out at 0.043 on every sensor of a clean pass).
        extra["measured_reading_m_s2"] = lambda: _gyro_reading(body, rate())
    return fx.EffectContext(accel_temperature_degC=rows[:, :m], accel_temperature_rate_degC_s=rows[:, m + 4:2 * m + 4],
                            box_temperature_degC=col(rows[:, m]), hpt_bar=col(rows[:, m + 1]),
                            bus_voltage_V=col(rows[:, m + 2]), bus_voltage_nominal_V=body.bus_nominal_V,
                            sensor_azimuth_rad=fx.sensor_azimuth_rad(body.stack("position_m")),
                            housekeeping_dynamics=lambda: _dynamics_of(rows, m),
                            accel_reference_temperature_degC=body.stack("t_ref_degC"),
                            spin_axis=principal_axes(body.preflight_inertia_kg_m2).axes[:, 2], **extra)


def _dynamics_of(rows: np.ndarray, m: int) -> dict[str, np.ndarray]:
    """The housekeeping rows' dynamics columns by name; SignalError where the rows were built without them."""
    if rows.shape[1] < row_width(m):
        raise fx.SignalError("the housekeeping rows carry no dynamics (the block builder was made without them)")
    return hk_dynamics.split(rows[:, 2 * m + 4:], m)


def _gyro_reading(body: Body, rate_rad_s: np.ndarray) -> np.ndarray:
    """Eq. 16's steady reading (N, M) at these rates (tank axes) and the body's predicted c.m."""
    z = np.zeros_like(rate_rad_s)
    return readings(body.stack("direction"), body.stack("position_m"), np.broadcast_to(body.cm_predicted_m, z.shape),
                    rate_rad_s, z, z, z, z)


def _regressors(terms: tuple[str, ...], rows: np.ndarray, m: int, body: Body,
                sun_azimuth: Callable[[], np.ndarray] | None = None, **blocks: np.ndarray) -> np.ndarray:
    """(N, M, K) regressors of the linear terms from housekeeping rows and `blocks` (t_s,
    gyro_rad_s: telemetry_context).

    Eq. 20's terms come from model.error_model, effects from their term (streamest/effects/), the
    dip shift from preprocess.dips (its causal deficit): one definition each.
    """
    T, Tb, hpt, dip = rows[:, :m], rows[:, m], rows[:, m + 1], rows[:, m + 3]
    eq20 = error_model.regressors(T, Tb[:, None], hpt[:, None], np.zeros_like(T))
    ctx = telemetry_context(rows, m, body, sun_azimuth, **blocks)
    cols = []
    for term in terms:
        if term in error_model.TERM_KEYS:
            cols.append(eq20[..., error_model.TERM_KEYS.index(term)])
        elif term == dips.DIP_TERM:
            cols.append(np.broadcast_to(-dip[:, None], T.shape))  # the reading drops by k per volt of dip
        else:
            if fx.get(term).target != "accel":
                raise ValueError(f"{term!r} is a {fx.get(term).target} term, not an accelerometer one")
            try:
                cols.append(np.broadcast_to(fx.get(term).regressor(ctx), T.shape))
            except fx.SignalError as exc:
                raise ValueError(f"the EKF cannot compute the regressor of effect {term!r} from telemetry: {exc}") from None
    return np.stack(cols, axis=2) if cols else np.zeros(T.shape + (0,))


def can_estimate(term: str, body: Body) -> bool:
    """Whether a model file may declare this error term: the EKF computes its regressor from
    telemetry, or the kernel carries it from the state (a state-dependent effect)."""
    m = body.n_accel
    if term in fx.REGISTRY and fx.get(term).state_dependent:
        return True
    if fx.traced.is_traced(term) and fx.get(term).target == "torque":
        return True  # a torque term of telemetry: [state] torque_terms (torque_regressors)
    try:
        _regressors((term,), np.zeros((1, row_width(m))), m, body, lambda: np.zeros(1), t_s=np.zeros(1),
                    gyro_rad_s=np.zeros((1, 3)))
    except (ValueError, KeyError):
        return False
    return True


RESTART_BLOCKS = ("rate_rad_s", "torque_N_m")  # what a new pass starts afresh


def set_afresh(run: EkfRun, name: str, value: np.ndarray, sigma: np.ndarray, mask: np.ndarray) -> None:
    """A state block starts again: its value, its sigma, no correlation with the rest (marked in mask)."""
    sl = run.model.layout.slices[name]
    run.x[sl] = value
    run.P[sl, :] = 0.0
    run.P[:, sl] = 0.0
    run.P[sl, sl] = np.diag(np.asarray(sigma, float) ** 2)
    mask[sl] = True


def restart(run: EkfRun, gyro_mean_rad_s: np.ndarray) -> np.ndarray:
    """A new pass after a long gap: the motion starts afresh, the calibration carries over.

    The rate is taken from the gyros (less the estimated bias) with its prior uncertainty and no
    correlation with the rest; the torque likewise; the c.m. is loosened as after a manoeuvre.
    The filter does not predict through the gap. Returns the rows set afresh (for the smoother).
    """
    L, model = run.model.layout, run.model
    G = np.linalg.pinv(run.body.gyro.axes)
    bias = run.x[L.slices["gyro_bias_rad_s"]] if L.has("gyro_bias_rad_s") else np.zeros(3)
    mask = np.zeros(L.n, bool)
    for name in RESTART_BLOCKS:
        if L.has(name):
            value = (gyro_mean_rad_s - bias) @ G.T if name == "rate_rad_s" else 0.0
            set_afresh(run, name, value, L.initial_sigma[L.slices[name]], mask)
    if L.has("cm_m"):
        sl = L.slices["cm_m"]
        run.P[sl, sl] += np.eye(3) * model.manoeuvre_cm_density ** 2 * model.settle_s
    run.t_last = np.nan
    run.restarts += 1
    return mask


HOLD_S = 1.0  # a firing's settling starts 1 s before its event: frames this close to a span's end wait


def _hold_from_ns(run: EkfRun, frames) -> float:
    """Where the span's held-back tail starts (ns): the averaging block that holds the last frame
    whose accelerometer partner (the lag) or whose firing (HOLD_S) may still be in the next span."""
    n = len(frames)
    if n == 0:
        return -np.inf
    t = frames.t_ns
    j = min(n - lag_frames(run.body), int(np.searchsorted(t, t[-1] - HOLD_S * 1e9)))
    if j <= 0:
        return -np.inf
    blk = frames.counter.astype(np.int64) // run.model.average_frames
    i0 = j
    while i0 > 0 and blk[i0 - 1] == blk[j]:
        i0 -= 1
    # A new pass takes its rate from its first second of gyro frames (restart): it waits until
    # that second is whole, whatever the cut.
    gap = RESTART_GAP_S * 1e9
    starts = np.flatnonzero(np.diff(t) > gap) + 1
    if not np.isnan(run.t_last) and t[0] - run.t_last * 1e9 > gap:
        starts = np.r_[0, starts]
    if len(starts) and starts[-1] < i0 < starts[-1] + int(run.body.sample_rate_hz):
        i0 = int(starts[-1])
    return float(t[i0]) if i0 > 0 else -np.inf


def _split(tel: Telemetry, cut_ns: float) -> tuple[Telemetry, Telemetry]:
    """(before, from) the cut, by sample time (masks: a link may deliver frames out of order).

    The events all go with the part filtered now, if it has frames: a firing's settling starts
    HOLD_S before its event, and those frames may be on either side of the cut.
    """
    f, hk, x = tel.frames, tel.housekeeping, tel.aux
    fa, ha = f.t_ns < cut_ns, hk.t_ns < cut_ns
    xa = None if x is None else x.t_ns < cut_ns
    now = bool(fa.any())
    return (Telemetry(f.take(fa), hk.take(ha), list(tel.events) if now else [], None if x is None else x.take(xa)),
            Telemetry(f.take(~fa), hk.take(~ha), [] if now else list(tel.events), None if x is None else x.take(~xa)))


def run_span(run: EkfRun, tel: Telemetry, final: bool = False) -> None:
    """Filter one span of telemetry; the state carries over (a long gap inside starts a new pass).

    The span's last second waits for the next span (run.pending; finish() filters it at the end),
    so that averaging blocks, the accelerometers' lag and a firing's lead never straddle a span
    boundary: the result does not depend on how the telemetry was cut into spans.
    """
    if run.pending is not None:
        tel = Telemetry.concat([run.pending, tel], run.body.accel_names)
        run.pending = None
    if not final:
        tel, run.pending = _split(tel, _hold_from_ns(run, tel.frames))
    t_all = tel.frames.t_ns
    # The held-back tail's first counts complete the last frames' accelerometer pairs, unless a
    # new pass starts there.
    held = run.pending.frames if run.pending is not None else None
    lookahead = hk_ahead = aux_ahead = None
    if held is not None and len(held) and len(t_all) and held.t_ns[0] - t_all[-1] <= RESTART_GAP_S * 1e9:
        lookahead = held.accel_counts[:lag_frames(run.body)]
        hk_ahead, aux_ahead = run.pending.housekeeping, run.pending.aux
    cuts = np.flatnonzero(np.diff(t_all) > RESTART_GAP_S * 1e9) + 1 if len(t_all) > 1 else []
    if len(cuts):
        # Events before the first frame go with the first piece, those after the last with the last.
        edges = [None] + [int(t_all[i]) for i in cuts] + [None]
        for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            last = k == len(edges) - 2
            _run_piece(run, tel.between(a, b), lookahead if last else None, hk_ahead if last else None,
                       aux_ahead if last else None)
    else:
        _run_piece(run, tel, lookahead, hk_ahead, aux_ahead)


def finish(run: EkfRun) -> None:
    """Filter the tail the last span held back (the end of the telemetry)."""
    if run.pending is not None:
        run_span(run, Telemetry.concat([], run.body.accel_names), final=True)


def _run_piece(run: EkfRun, tel: Telemetry, lookahead: np.ndarray | None = None, hk_ahead=None,
               aux_ahead=None) -> None:
    body, model, L = run.body, run.model, run.model.layout
    b = run.blocks.build(tel, run.t_last, lookahead, hk_ahead)
    if b is None:
        return
    m = body.n_accel
    f, t, a, a_ok, g, g_ok = b.frames, b.t_s, b.accel_m_s2, b.accel_ok, b.gyro_rad_s, b.gyro_ok
    rows, boost, freeze, starts, blk, restarted = b.hk_rows, b.boost, b.freeze, b.starts, b.block, b.restarted
    reset = None
    if restarted:
        reset = restart(run, f.gyro_rad_s[: int(body.sample_rate_hz)].astype(float).mean(axis=0))
    nb = model.average_frames
    X = _regressors(L.accel_terms, rows, m, body, lambda: run.blocks.sun_azimuth(b), t_s=t, gyro_rad_s=g)
    q_var = L.process_noise_density ** 2
    q_boost = np.zeros(L.n)
    q_boost[L.slices["rate_rad_s"]] = model.manoeuvre_rate_density ** 2
    if L.has("torque_N_m"):
        q_boost[L.slices["torque_N_m"]] = model.manoeuvre_torque_density ** 2
    if L.has("cm_m"):
        q_boost[L.slices["cm_m"]] = model.manoeuvre_cm_density ** 2
    # Without the accelerometers (manoeuvres, switch-on) the gyros alone cannot tell the inertia
    # along the curve of equal nutation frequency: there they move only rate and torque.
    boost_gain = np.zeros(L.n)
    boost_gain[L.slices["rate_rad_s"]] = 1.0
    if L.has("torque_N_m"):
        boost_gain[L.slices["torque_N_m"]] = 1.0
    inputs = np.hstack([kernel_inputs.pack_inputs(len(t), **_rotor_input(run, tel, f, starts, t, restarted, aux_ahead),
                                                  known_torque_drift=known_torque_rate(run, tel, t)),
                        torque_regressors(run, tel, t, rows, g)])
    a0 = body.accelerometers[0]
    white = body.stack("noise_m_s2") / lowpass_noise_gain(a0.lowpass_hz, body.sample_rate_hz, a0.lowpass_order)
    r_accel = white ** 2 / nb
    r_gyro = np.full(3, body.gyro.noise_rad_s ** 2 / nb)
    if run.noise_var is not None:
        r_accel, r_gyro = run.noise_var
    p = principal_axes(body.preflight_inertia_kg_m2)
    prior_ratios = p.moments_kg_m2[:2] / body.preflight_major_moment_kg_m2
    decim = max(1, int(round(body.sample_rate_hz / nb)))  # about one output per second
    emit = (blk % decim == 0).astype(np.uint8)  # by absolute block number: the same outputs however cut
    if run.stats.shape[1] == 0:
        run.stats = kf.new_counters(m + 3)
    ix, tm = kernel_inputs.index(L), kernel_inputs.terms(L, body)
    geo = kf.Geometry(body.stack("direction"), body.stack("position_m"), np.ascontiguousarray(body.gyro.axes),
                      body.cm_predicted_m, p.axes, body.preflight_major_moment_kg_m2, prior_ratios)
    tu = kf.Tuning(q_var, q_boost, boost_gain, r_accel, r_gyro, model.gate_chi2, nb / body.sample_rate_hz)
    a, X = np.ascontiguousarray(a), np.ascontiguousarray(X)
    if restarted:
        run.acquisition.t_s.clear()
        run.acquisition.rate_rad_s.clear()
    # The inertia acquisition splits the piece where its stretch of quiet gyro data is complete.
    split = None
    if model.acquire_s > 0 and not run.acquisition.done and L.has("inertia_ratios"):
        quiet = (boost == 0) & g_ok.all(axis=1)
        split = acquisition.gather(run.acquisition, t, g @ np.linalg.pinv(body.gyro.axes).T, quiet, model.acquire_s)
    bounds = [(0, len(t))] if split is None else [(0, split + 1), (split + 1, len(t))]
    for i0, i1 in bounds:
        if i0 > 0:
            reset = _acquire(run, p.axes)
        if i1 <= i0:
            continue
        sl = slice(i0, i1)
        frames = kf.Frames(t[sl], a[sl], a_ok[sl], g[sl], g_ok[sl], X[sl], boost[sl], freeze[sl], emit[sl],
                           inputs[sl])
        out = kf.Output.for_frames(frames, L.n)
        if run.calls is not None:
            run.calls.add(frames, ix, geo, tm, tu, run.x, run.P, run.t_last, run.stats, reset)
        done, written, run.t_last = kf.run_span(run.x, run.P, frames, ix, geo, tm, tu, run.t_last, run.stats,
                                                out, kf.Store.none(L.n, m))
        if done < 0:
            raise FloatingPointError(f"the EKF state diverged at t = {t[i0 - 1 - done]:.2f} s (frame block {-1 - done} "
                                     f"of the span starting at {t[0]:.1f} s); the model file's tuning does not fit this pass")
        out = out.written(written)
        run.trace_t.append(out.t)
        run.trace_x.append(out.x)
        run.trace_sig.append(out.sig)
        run.trace_stats.append(out.stats)
        reset = None
    run.frames += len(f)


def known_torque_rate(run: EkfRun, tel: Telemetry, t_blk: np.ndarray) -> np.ndarray:
    """(blocks, 3) N m/s, tank axes: the drift of the model file's known torques ([known_torque]) over
    the interval ending at each block, value times the term's change (streamest/effects/).

    The torque state stays the whole external torque (the truth check compares it as such); the
    known part of its change is no longer left to the random walk.
    """
    out = np.zeros((len(t_blk), 3))
    if not run.model.known_torque or not len(t_blk):
        return out
    _leak_onset(run, tel, t_blk)
    t_prev = np.r_[t_blk[0] if np.isnan(run.known_torque_last_s) else run.known_torque_last_s, t_blk[:-1]]
    dt = t_blk - t_prev

    def value(tt: np.ndarray) -> np.ndarray:
        ctx = fx.EffectContext(time_since_leak_s=(tt - run.leak_onset_s)[:, None])
        return sum(v * np.broadcast_to(fx.get(name).regressor(ctx), (len(tt), 3)) for name, v in run.model.known_torque)

    out[:] = np.where((dt > 0)[:, None], (value(t_blk) - value(t_prev)) / np.where(dt > 0, dt, 1.0)[:, None], 0.0)
    run.known_torque_last_s = float(t_blk[-1])
    return out


def _leak_onset(run: EkfRun, tel: Telemetry, t_blk: np.ndarray) -> float:
    """When the leak began (preprocess/leak_onset.py), as far as the telemetry so far tells."""
    if np.isnan(run.leak_onset_s):
        hk = tel.housekeeping
        run.leak_onset_s = leak_onset_s(tel.events, float(hk.hpt_bar[0]) if len(hk) else np.nan, float(t_blk[0]))
    run.leak_onset_s = min([run.leak_onset_s] + [e.t_s for e in tel.events if e.kind == "tank_open"])
    return run.leak_onset_s


def torque_regressors(run: EkfRun, tel: Telemetry, t_blk: np.ndarray, rows: np.ndarray,
                      gyro_rad_s: np.ndarray | None = None) -> np.ndarray:
    """(blocks, 3 T): g of each torque term of the state whose term is telemetry (models.Terms; a
    state-dependent one is computed by the kernel, zeros here), from the blocks' housekeeping rows
    (telemetry_context) and the time since the leak."""
    names = run.model.layout.torque_terms
    out = np.zeros((len(t_blk), 3 * len(names)))
    telemetry = [(k, fx.get(n)) for k, n in enumerate(names) if not fx.get(n).state_dependent]
    if not telemetry or not len(t_blk):
        return out
    ctx = telemetry_context(rows, run.body.n_accel, run.body, time_since_leak_s=t_blk - _leak_onset(run, tel, t_blk),
                            t_s=t_blk, gyro_rad_s=gyro_rad_s)
    for k, e in telemetry:
        out[:, 3 * k:3 * k + 3] = np.broadcast_to(e.regressor(ctx), (len(t_blk), 3))
    return out


def _rotor_input(run: EkfRun, tel: Telemetry, f, starts: np.ndarray, t_blk: np.ndarray, restarted: bool,
                 aux_ahead=None) -> dict[str, np.ndarray]:
    """An internal rotor over the interval ending at each block, as the kernel's inputs by name
    (models.INPUT: rotor_h, rotor_h_dot for a rotor the model file gives, rotor_speed,
    rotor_speed_dot for one in the state; models.rotor_momentum); {} without a rotor.

    w is the block mean of the rotor's speed (its channel interpolated to the frame times, its lag
    taken out: preprocess/rotor_speed.py, body.rotors; aux_ahead, the held-back tail's channel,
    for the reading past the piece's end), held at
    the interval's mean, and w' its change from the previous block over the interval, so that the
    prediction between two blocks exchanges exactly the momentum the rotor took. A rotor given in
    the model file (J_r, axis) fills h and h'; one in the state (rotor_momentum_kg_m2 = k) w, w'.
    """
    rotor = run.model.rotor
    if rotor is None:
        return {}
    aux = tel.aux
    if aux is None or rotor.channel not in aux.accel_names:
        have = ", ".join(aux.accel_names) if aux is not None else "none"
        raise ValueError(f"the model's rotor needs the auxiliary channel {rotor.channel!r}; "
                         f"the recording has {have}")
    if aux_ahead is not None and len(aux_ahead.t_ns):  # the channel's lag reads a little past the piece
        aux = Series.concat([aux, aux_ahead], "Auxiliary", aux.accel_names)
    w_r = channel_speed_rad_s(f.t_ns, aux, rotor.channel, run.body)
    ends = np.r_[starts[1:], len(w_r)]
    w = np.add.reduceat(w_r, starts) / (ends - starts)
    prev_t, prev_w = (t_blk[0], w[0]) if run.rotor_last is None or restarted else run.rotor_last
    t_prev = np.r_[prev_t, t_blk[:-1]]
    w_prev = np.r_[prev_w, w[:-1]]
    dt = t_blk - t_prev
    w_mid = 0.5 * (w + w_prev)
    w_dot = np.where(dt > 0, (w - w_prev) / np.where(dt > 0, dt, 1.0), 0.0)
    run.rotor_last = (t_blk[-1], w[-1])
    if rotor.axis is None:
        return {"rotor_speed": w_mid, "rotor_speed_dot": w_dot}
    k = rotor.inertia_kg_m2 * rotor.axis
    return {"rotor_h": np.outer(w_mid, k), "rotor_h_dot": np.outer(w_dot, k)}


def measure_noise(rec: Recording, run: EkfRun, window_s: tuple | None) -> tuple[np.ndarray, np.ndarray]:
    """The variances of one update measured on the data (ekf/noise.py): accelerometers (M,), gyros (3,)."""
    body, nb = run.body, run.model.average_frames
    tel = rec.read(*(window_s if window_s is not None else (None, None)))
    f = tel.frames
    temps = np.broadcast_to(body.stack("t_ref_degC"), f.accel_counts.shape)
    a = convert.to_m_s2(f.accel_counts, temps, body)
    sa = block_mean_noise(f.t_s, a, nb)
    sg = block_mean_noise(f.t_s, f.gyro_rad_s.astype(float), nb)
    return sa ** 2, sg ** 2


def _acquire(run: EkfRun, Q0: np.ndarray) -> np.ndarray | None:
    """Restart the inertia (and torque) from Eqs. 9-15 on the acquisition stretch; the rows reset."""
    L, model, acq = run.model.layout, run.model, run.acquisition
    bias = run.x[L.slices["gyro_bias_rad_s"]] if L.has("gyro_bias_rad_s") else np.zeros(3)
    est, reason = acquisition.identify(acq, run.body, Q0, bias)
    t_end = acq.t_s[-1]
    acq.done = True
    acq.t_s, acq.rate_rad_s = [], []
    if est is None:
        acq.result = {"t_s": t_end, "used": False, "reason": reason}
        return None
    C = run.body.preflight_major_moment_kg_m2
    values = {"inertia_ratios": est.moments_kg_m2[:2] / C}
    sigmas = {"inertia_ratios": np.full(2, model.acquire_ratio_sigma)}
    if L.has("inertia_axes_rad"):
        values["inertia_axes_rad"] = acquisition.axes_rotation(Q0, est.axes)
        sigmas["inertia_axes_rad"] = np.asarray(model.acquire_axes_sigma_rad, float)
    if L.has("torque_N_m"):  # the torque learnt so far compensated the old axes
        values["torque_N_m"] = est.torque_tank_N_m
        sigmas["torque_N_m"] = L.initial_sigma[L.slices["torque_N_m"]]
    mask = np.zeros(L.n, bool)
    for name, v in values.items():
        set_afresh(run, name, v, sigmas[name], mask)
    acq.result = {"t_s": t_end, "used": True, "inertia_ratios": values["inertia_ratios"].tolist(),
                  "inertia_axes_rad": values.get("inertia_axes_rad", np.zeros(3)).tolist(),
                  "torque_N_m": values.get("torque_N_m", np.zeros(3)).tolist()}
    return mask


def replay(path: str | Path, model_path: str | Path | None = None, body: Body | None = None,
           progress: Callable[[float], None] | None = None, smooth: bool = False,
           window_s: tuple[float, float] | None = None, afresh_at: tuple[float, str] | None = None,
           prior_mean: dict[str, np.ndarray] | None = None,
           noise_window_s: tuple[float, float] | None = None) -> EkfRun:
    """Run the EKF over a recording (truth topics are never read); smooth=True adds the RTS pass (run.smoothed).

    prior_mean: block name -> the prior's mean for that block instead of initial_state's (an
    iterated filter re-centring a block the body does not describe, e.g. a rotor's k).

    window_s = (start, end), s of recording time: filter only the telemetry in [start, end).
    noise_window_s: where a model file's noise = "from_data" is measured, if not on the window
    filtered (a part of a throw filtered with the whole throw's noise, so that the two filters
    weigh the data alike).
    afresh_at = (t_s, block): at t_s the zero-mean block (an error term) starts again from its
    prior, uncorrelated, while the rest of the state carries on; run.before_afresh = (x, P) just
    before. The block's final estimate then rests on the data after t_s alone (the diagnosis'
    replication on the second half, without a cold start).
    """
    rec = Recording(path)
    body = body or rec.body()
    model = load_model(body, model_path)
    if window_s is None:
        window_s = recording_window_s(rec)  # an imported log: only its free flight is rigid-body motion
    run = None
    end_ns = max((c.end_ns for c in rec.chunks), default=1)
    start_ns = min((c.start_ns for c in rec.chunks), default=0)
    share = 0.5 if smooth else 1.0  # the smoother's backward pass costs about as much as the forward one
    if smooth and (window_s is not None or afresh_at is not None):
        raise ValueError("replay: smooth cannot be combined with window_s, afresh_at or a free-flight window")
    if afresh_at is not None and not model.layout.has(afresh_at[1]):
        raise ValueError(f"replay: afresh_at names {afresh_at[1]!r}, not a block of the model's state")
    for i, span in rec.chunk_spans():
        if window_s is not None:
            span = span.between(int(window_s[0] * 1e9), int(window_s[1] * 1e9))
        if not len(span.frames) and run is None:
            continue
        if progress:
            progress(share * min(1.0, (int(span.frames.t_ns[-1]) - start_ns) / max(end_ns - start_ns, 1)))
        if run is None:
            x0, P0 = initial_state(model, body, span.frames.gyro_rad_s[:30].astype(float).mean(axis=0) @ np.linalg.pinv(body.gyro.axes).T)
            for name, mean in (prior_mean or {}).items():
                if not model.layout.has(name):
                    raise ValueError(f"replay: prior_mean names {name!r}, not a block of the model's state")
                x0[model.layout.slices[name]] = mean
            run = EkfRun(model, body, x0, P0, window_s=window_s)
            if model.noise_from_data:
                run.noise_var = measure_noise(rec, run, noise_window_s or window_s)
        if smooth and run.calls is None:
            run.calls = smoother.Calls()
        if afresh_at is not None and len(span.frames) and span.frames.t_s[-1] >= afresh_at[0]:
            t_ns = int(round(afresh_at[0] * 1e9))
            run_span(run, span.between(None, t_ns))
            finish(run)
            run.before_afresh = (run.x.copy(), run.P.copy())
            name = afresh_at[1]
            sl = run.model.layout.slices[name]
            set_afresh(run, name, 0.0, run.model.layout.initial_sigma[sl], np.zeros(run.model.layout.n, bool))
            span, afresh_at = span.between(t_ns, None), None
        run_span(run, span)
    if run is not None:
        finish(run)
    if run is None:
        raise ValueError(f"{path}: no MSS frames to filter" + (f" in {window_s} s" if window_s else ""))
    if smooth:
        run.smoothed = smoother.smooth(run, (lambda u: progress(0.5 + 0.5 * u)) if progress else None)
        run.calls = None
    return run
