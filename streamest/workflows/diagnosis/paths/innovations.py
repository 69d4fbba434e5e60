"""Evidence path "ekf-innovations": each sensor's EKF innovations against the dictionary's signals.

Input: the EKF's mean innovation per output sample (~1 s) and sensor (the filter's counters,
ekf/filter.py OUT), and the dictionary's signals at the same times, built from the recording's
housekeeping by the EKF's own causal code (preprocess/housekeeping.py and the telemetry context,
preprocess/context.py) and from the filter's state (rate, c.m.: the reading by Eq. 16). Per
channel, what the model already carries (a constant, the reading or the rates, its linear terms)
is the nuisance; the selection, the misfit and the signature are tracer.py's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .... import effects as fx
from ....config.body import Body
from ....ekf.filter import out_counters
from ....ekf.state import EkfRun
from ....model.kinematics import readings
from ....preprocess import context, dips, hk_dynamics, housekeeping, rates, revolution_phase
from ....telemetry.mcap_io import Recording
from .. import dictionary
from ..evidence import ALPHA, Evidence, PassContext
from ..fit_check import ekf_run
from ..tracer import (MAX_TERMS, MISFIT_P, SHARED_WINDOW_S, WALK_SHARED, ChannelTrace, TraceResult, finding,
                      misfit, project, select, signature, window_means)

@dataclass
class Residuals:
    """The EKF's residuals at its output samples: t_s (K,), y (K, C) (nan where not all updates were accepted)."""

    t_s: np.ndarray
    y: np.ndarray
    channels: tuple[str, ...]
    targets: tuple[str, ...]  # "accel" or "gyro" per channel
    rate_rad_s: np.ndarray  # (K, 3) the filter's rate, tank axes
    cm_m: np.ndarray  # (K, 3)


def residuals(run: EkfRun) -> Residuals:
    """Mean innovation per output sample and sensor, from the filter's counters (differences of the cumulative sums)."""
    body, L = run.body, run.model.layout
    t = np.concatenate(run.trace_t)
    X = np.concatenate(run.trace_x)
    st = np.concatenate(run.trace_stats)
    d = out_counters(np.diff(np.concatenate([np.zeros((1,) + st.shape[1:]), st]), axis=0))
    acc = d.accepted
    full = np.median(acc[acc > 0]) if np.any(acc > 0) else 1.0
    y = np.where(acc >= full, d.signed_sum / np.maximum(acc, 1), np.nan)
    # Where the accelerometers were withheld (a firing and its settling, a switch-on) the gyros'
    # updates move only the rate and the torque: their innovations there carry the manoeuvre.
    y[~np.all(acc[:, :body.n_accel] >= full, axis=1)] = np.nan
    y[0] = np.nan  # the first sample's counters start the pass
    names = tuple(body.accel_names) + tuple(body.gyro.names)
    cm = X[:, L.slices["cm_m"]] if L.has("cm_m") else np.tile(body.cm_predicted_m, (len(t), 1))
    return Residuals(t, y, names, ("accel",) * body.n_accel + ("gyro",) * 3, X[:, L.slices["rate_rad_s"]], cm)


def context_rows(rec: Recording, body: Body, t_s: np.ndarray) -> tuple[np.ndarray, object]:
    """Housekeeping rows (preprocess/housekeeping.py, with the EKF's causal dynamics) at t_s, and the housekeeping."""
    ser, _ev = rec.read_series(["/mss/housekeeping"])
    hk = ser["/mss/housekeeping"]
    deficit, _ = dips.causal_deficit(hk.t_s, hk.bus_voltage_V, None)
    slope, _ = rates.causal_slope(hk.t_s, hk.accel_temperature_degC, deficit, None)
    rows = housekeeping.rows(hk, deficit, slope, hk_dynamics.HkDynamics())
    return np.column_stack([np.interp(t_s, hk.t_s, rows[:, k]) for k in range(rows.shape[1])]), (hk, deficit)


def signal_context(rec: Recording, body: Body, res: Residuals) -> tuple[np.ndarray, dict]:
    """(rows at the samples, the block signals: time, readings by Eq. 16 from the state, gyro outputs, sun azimuth)."""
    rows, (hk, deficit) = context_rows(rec, body, res.t_s)
    S, R = body.stack("direction"), body.stack("position_m")
    zero = np.zeros_like(res.rate_rad_s)
    reading = readings(S, R, res.cm_m, res.rate_rad_s, zero, zero, zero, zero)  # the nuisance's scale regressor
    gyro = res.rate_rad_s @ body.gyro.axes.T
    tracker = revolution_phase.PhaseTracker()
    sun = revolution_phase.causal_sun_azimuth(res.t_s, res.rate_rad_s[:, 1], hk.t_s, deficit, tracker)
    return rows, {"t_s": res.t_s, "reading_m_s2": reading, "gyro_rad_s": gyro, "sun": sun}


def dictionary_values(target: str, rows: np.ndarray, sig: dict, body: Body,
                      names: list[str] | None = None) -> tuple[list[str], np.ndarray]:
    """(signal names, values (K, width, Q)) of a target's dictionary (or the given traced terms)."""
    sigs = dictionary.signals(target, tuple(body.accel_names)) if names is None else names
    terms = [fx.traced.name(target, s) for s in sigs]
    if target == "accel":
        V = context.linear_regressors(tuple(terms), rows, body, lambda: sig["sun"], t_s=sig["t_s"],
                                      gyro_rad_s=sig["gyro_rad_s"])
        return sigs, V
    ctx = context.from_rows(rows, body, lambda: sig["sun"], t_s=sig["t_s"], gyro_rad_s=sig["gyro_rad_s"])
    width = 3
    V = np.stack([np.broadcast_to(fx.get(t).regressor(ctx), (len(rows), width)) for t in terms], axis=2)
    return sigs, V


def _present(names: list[str], V: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The signals the recording has: one of a channel it does not carry (read as nan, which its causal
    rate leaves nan but for its first samples) is no candidate."""
    there = np.all(np.isfinite(V), axis=(0, 1))
    return [n for n, k in zip(names, there) if k], V[:, :, there]


def nuisance(target: str, j: int, rows: np.ndarray, sig: dict, body: Body, model_terms: tuple[str, ...]) -> np.ndarray:
    """(K, p) what the model already carries for channel j: a constant, the reading or the rates, its linear terms."""
    K = len(rows)
    cols = [np.ones(K)]
    if target == "accel":
        cols.append(sig["reading_m_s2"][:, j])
        if model_terms:
            X = context.linear_regressors(model_terms, rows, body, lambda: sig["sun"], t_s=sig["t_s"],
                                          gyro_rad_s=sig["gyro_rad_s"])
            cols += [X[:, j, k] for k in range(X.shape[2])]
    else:
        rate = sig["gyro_rad_s"] @ np.linalg.pinv(body.gyro.axes).T
        cols += [rate[:, k] for k in range(3)]
    N = np.column_stack(cols)
    return N[:, np.ptp(N, axis=0) > 0] if N.shape[1] > 1 else N


def trace(run: EkfRun, rec: Recording, alpha: float = ALPHA, max_terms: int = MAX_TERMS) -> TraceResult:
    """Trace every channel's residual (the EKF run of the model to test) to the dictionary's signals."""
    body = run.body
    res = residuals(run)
    rows, sig = signal_context(rec, body, res)
    model_terms = tuple(tm for tm in run.model.layout.accel_terms)
    dicts = {tg: _present(*dictionary_values(tg, rows, sig, body)) for tg in ("accel", "gyro")}
    C = len(res.channels)
    Q = max(len(v[0]) for v in dicts.values())
    thr = alpha / (Q * (C + 1))  # the channels and the torque loop
    dt = float(np.median(np.diff(res.t_s)))
    spin = float(np.median(np.linalg.norm(res.rate_rad_s, axis=1)))
    out = []
    left = np.full(res.y.shape, np.nan)  # each channel's residual after what was found
    for j, (ch, tg) in enumerate(zip(res.channels, res.targets)):
        jj = j if tg == "accel" else j - body.n_accel
        ok = np.isfinite(res.y[:, j])
        names, V = dicts[tg]
        D, y = V[ok, jj, :], res.y[ok, j]
        N = nuisance(tg, jj, rows[ok], {k: (v[ok] if np.ndim(v) else v) for k, v in sig.items()}, body, model_terms)
        ctr = ChannelTrace(ch, tg)
        r0 = project(N, y)
        ctr.rms_before, ctr.misfit_before = float(r0.std()), misfit(r0, dt)
        half = len(y) // 2
        sel, ctr.tried, r = select(y, N, D, names, thr, max_terms, (np.arange(half), np.arange(half, len(y))))
        ctr.found = [finding(ch, tg, names[k], b, z, t, hz, drop, thr, "ekf-innovations")
                     for k, b, z, t, hz, drop in sel]
        ctr.rms_after, ctr.misfit_after = float(r.std()), misfit(r, dt)
        left[ok, j] = r
        if ctr.misfit_after["p"] < MISFIT_P:
            ctr.signature = signature(r, res.t_s[ok], sig["sun"][ok], spin)
        out.append(ctr)
    _shared(out, left, targets=res.targets, dt_s=dt)
    return TraceResult(out, Q, thr, dt)


def _shared(channels: list[ChannelTrace], left: np.ndarray, targets: tuple[str, ...], dt_s: float) -> None:
    """Mark in each unexplained channel's signature how its slow residual goes with the other sensors'
    of its kind (the correlation of SHARED_WINDOW_S means): a bias walk is one sensor's, so a wander
    shared with another sensor (as a c.m. or rate misfit is, on a pair) is not proposed as a walk."""
    for j, c in enumerate(channels):
        if c.signature is None:
            continue
        same = [k for k in range(len(channels)) if k != j and targets[k] == targets[j]]
        cor = {}
        for k in same:
            ok = np.isfinite(left[:, j]) & np.isfinite(left[:, k])
            a, _w = window_means(left[ok, j], SHARED_WINDOW_S, dt_s, 8)
            b, _w = window_means(left[ok, k], SHARED_WINDOW_S, dt_s, 8)
            if a is not None:
                cor[channels[k].channel] = float(np.corrcoef(a, b)[0, 1])
        c.signature["slow_correlation"] = cor
        walk = c.signature.get("random_walk")
        if walk and cor and max(abs(v) for v in cor.values()) >= WALK_SHARED:
            other = max(cor, key=lambda k: abs(cor[k]))
            walk.update(replicated=False, shared_with=other)
            c.signature.pop("random_walk_density_per_sqrt_s", None)


@dataclass
class InnovationsEvidence:
    """The innovations traced, and the EKF run they came from (with its summary for before/after)."""

    trace: TraceResult
    run: EkfRun | None
    estimates: dict  # fit_check.ekf_run's summary of the run ({"diverged": why} if it diverged)


class InnovationsPath:
    """The dictionary's signals on the EKF's innovations, with the model file the stage starts from."""

    name, stage = "ekf-innovations", "signals"

    def applies(self, p: PassContext) -> bool:
        """Wherever the pass has batch intervals and the EKF runs (a log without housekeeping has no signals)."""
        return p.has_intervals and p.ekf

    def gather(self, p: PassContext, model=None) -> Evidence:
        """The EKF with the model, and its innovations traced (InnovationsEvidence)."""
        p.say("tracer: the EKF's innovations against the signals")
        run, est = ekf_run(p.path, model)
        te = trace(run, Recording(p.path), p.alpha) if run is not None else None
        return Evidence(self.name, self.stage, InnovationsEvidence(te, run, est))
