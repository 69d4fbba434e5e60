"""What a replay produces: the estimate recording (/estimate/<block>, /estimate/innovations at
about 1 Hz, one sample per message so that Foxglove plots every one), and the summary dictionary
(final.<state> = {value, sigma}, observability, NIS, counts; truth_check when the recording has
truth, for scoring only).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from .. import effects as fx
from ..effects import compiled

from ..model.inertia import principal_axes
from .acquisition import axes_rotation
from .filter import OUT, counters, out_counters
from ..telemetry.frames import Series
from ..telemetry.mcap_io import Recording, RecordingWriter

OBSERVED_FRACTION = 0.5  # a state whose sigma is still above this fraction of its prior: "not yet observed"


def _blocks(run) -> list[tuple[str, slice, tuple[str, ...]]]:
    L = run.model.layout
    return [(b.name, L.slices[b.name], L.names[L.slices[b.name]]) for b in L.blocks]


def estimate_topics(model, prefix: str = "/estimate") -> dict[str, str]:
    """Topic -> message type of what trace_series publishes for a model (known before the EKF starts)."""
    out = {f"{prefix}/{b.name}": "Estimate" for b in model.layout.blocks}
    out[f"{prefix}/innovations"] = "Innovations"
    return out


def trace_series(run, t_s: np.ndarray, X: np.ndarray, SG: np.ndarray, stats: np.ndarray,
                 stats_before: np.ndarray | None = None, prefix: str = "/estimate") -> dict[str, Series]:
    """Topic -> Series of estimate samples: one per state block, and the innovation statistics
    per sensor between consecutive samples (from the cumulative counters `stats`, (N, len(filter.OUT), sensors);
    stats_before: the counters at the sample before the first, zeros if None)."""
    t_ns = np.round(np.asarray(t_s) * 1e9).astype(np.int64)
    out = {f"{prefix}/{name}": Series("Estimate", {"t_ns": t_ns, "value": X[:, sl], "sigma": SG[:, sl]}, names)
           for name, sl, names in _blocks(run)}
    if len(stats):
        sensors = tuple(run.body.accel_names) + tuple(run.body.gyro.names)
        first = np.zeros((1,) + stats.shape[1:]) if stats_before is None else stats_before[None]
        d = out_counters(np.diff(np.concatenate([first, stats]), axis=0))
        nis = d.nis_sum / np.maximum(d.accepted, 1)
        out[f"{prefix}/innovations"] = Series("Innovations", {"t_ns": t_ns, "nis": nis, "accepted": d.accepted,
                                                               "rejected": d.rejected,
                                                               "mean": d.signed_sum / np.maximum(d.accepted, 1)},
                                              sensors)
    return out


def write_metadata(body, model, w: RecordingWriter) -> None:
    """The body and the filter model an estimate recording was made with."""
    w.add_metadata("streamest.body", body.to_dict())
    w.add_metadata("streamest.ekf", {"model": model.source, "names": list(model.layout.names)})


def write_estimates(run, path: str | Path, progress: Callable[[float], None] | None = None) -> Path:
    """The estimate recording: one topic per state block and one of innovation statistics (progress per topic)."""
    n = run.model.layout.n
    t = np.concatenate(run.trace_t) if run.trace_t else np.zeros(0)
    X = np.concatenate(run.trace_x) if run.trace_x else np.zeros((0, n))
    SG = np.concatenate(run.trace_sig) if run.trace_sig else np.zeros((0, n))
    st = np.concatenate(run.trace_stats) if run.trace_stats else np.zeros((0, len(OUT.names), 0))
    sm = getattr(run, "smoothed", None)
    parts = [trace_series(run, t, X, SG, st)]
    if sm is not None and len(sm.t):
        parts.append(trace_series(run, sm.t, sm.x, sm.sigma, np.zeros((0, len(OUT.names), 0)), prefix="/smoothed"))
    n, done = sum(len(p) for p in parts), 0
    with RecordingWriter(path, atomic=True) as w:
        write_metadata(run.body, run.model, w)
        for part in parts:
            for topic, s in part.items():
                w.write_messages(w.packets(topic, s, packet_ns=1))
                done += 1
                if progress:
                    progress(done / n)
    return Path(path)


def mean_nis(stats: np.ndarray) -> np.ndarray:
    """Per sensor, the mean NIS of the accepted updates (the filter's counters)."""
    c = counters(stats)
    return c.nis_sum / np.maximum(c.accepted, 1)


def offered_rms(stats: np.ndarray) -> np.ndarray:
    """Per sensor, the rms of the innovations of every update offered, gated ones too (the filter's counters)."""
    c = counters(stats)
    return np.sqrt((c.sq_sum + c.rejected_sq_sum) / np.maximum(c.accepted + c.rejected, 1))


def summary(run, recording: Recording | None = None) -> dict:
    """Final estimates with 1-sigma, observability, NIS and counts; truth_check if truth is present."""
    L = run.model.layout
    x, sig = run.x, np.sqrt(np.maximum(np.diag(run.P), 0.0))
    final: dict = {}
    not_observed = []
    for name, sl, names in _blocks(run):
        if name in ("accel_bias_m_s2", "accel_scale") or name.startswith("accel_term."):
            final[name] = {n: {"value": float(x[sl][j]), "sigma": float(sig[sl][j])}
                           for j, n in enumerate(run.body.accel_names)}
        elif name.startswith("gyro_term."):
            final[name] = {n: {"value": float(x[sl][j]), "sigma": float(sig[sl][j])}
                           for j, n in enumerate(run.body.gyro.names)}
        elif name == "inertia_ratios":
            final[name] = {"A_over_C": {"value": float(x[sl][0]), "sigma": float(sig[sl][0])},
                           "B_over_C": {"value": float(x[sl][1]), "sigma": float(sig[sl][1])}}
        else:
            final[name] = {"value": x[sl].tolist(), "sigma": sig[sl].tolist()}
        ratio = sig[sl] / L.initial_sigma[sl]
        not_observed += [n for n, r in zip(names, ratio) if r > OBSERVED_FRACTION]
    final.update(derived(run.model.layout, run.body, x, run.P))
    sensors = tuple(run.body.accel_names) + tuple(run.body.gyro.names)
    st = run.stats
    c = counters(st)
    out = {"frames": run.frames, "duplicates_dropped": run.duplicates, "passes": run.restarts + 1,
           "rejected": dict(zip(sensors, c.rejected.astype(int).tolist())),
           "withheld": dict(zip(sensors, c.withheld.astype(int).tolist())),
           "accepted": dict(zip(sensors, c.accepted.astype(int).tolist())),
           "nis": dict(zip(sensors, mean_nis(st).tolist())),
           "innovation_rms": dict(zip(sensors, np.sqrt(c.sq_sum / np.maximum(c.accepted, 1)).tolist())),
           # over every update offered, the gated ones too: a model that gets its worst innovations
           # gated out does not look better for it (the residual loop's comparison, ekf_only.worse)
           "innovation_rms_offered": dict(zip(sensors, offered_rms(st).tolist())),
           "final": final, "not_yet_observed": not_observed, "model": run.model.source,
           "acquisition": run.acquisition.result}
    if run.window_s is not None:
        out["window_s"] = list(run.window_s)
    if run.noise_var is not None:  # the noise of one update as measured on the window (ekf/noise.py)
        out["noise_from_data"] = dict(zip(sensors, np.sqrt(np.concatenate(run.noise_var)).tolist()))
    if run.model.rotor is not None:
        r = run.model.rotor
        out["rotor"] = {"channel": r.channel, "estimated": r.axis is None,
                        "axis": None if r.axis is None else r.axis.tolist(), "inertia_kg_m2": r.inertia_kg_m2}
    sm = getattr(run, "smoothed", None)
    if sm is not None:
        out["smoothed"] = {"samples": int(len(sm.t)),
                           "first": {n: {"value": float(v), "sigma": float(s)}
                                     for n, v, s in zip(L.names, sm.x_first, np.sqrt(np.maximum(np.diag(sm.P_first), 0)))}}
    if recording is not None and recording.has_truth:
        out["truth_check"] = truth_check(run, recording)
        if sm is not None and len(sm.t):
            out["smoothed"]["truth_check"] = trace_truth_check(run, recording)
    return out


def flat_final(final: dict, key: str = "value") -> list[float]:
    """A summary's final estimates (key="value") or sigmas (key="sigma") as one flat list, in its order."""
    out: list[float] = []
    for block in final.values():
        if key in block:
            v = block[key]
            out += list(v) if isinstance(v, list) else [v]
        else:
            out += [e[key] for e in block.values()]
    return out


def trace_truth_check(run, rec: Recording) -> dict:
    """Rate error of the filtered and smoothed traces against truth over the pass: rms error and rms z."""
    L = run.model.layout
    kin = rec.read_truth().get("/truth/kinematics")
    if kin is None or not len(kin) or not L.has("rate_rad_s"):
        return {}
    sm = run.smoothed
    t = np.concatenate(run.trace_t)
    r = L.slices["rate_rad_s"]
    out = {}
    for key, tt, X, S in (("filtered", t, np.concatenate(run.trace_x), np.concatenate(run.trace_sig)),
                          ("smoothed", sm.t, sm.x, sm.sigma)):
        ref = kin.rate_rad_s[np.searchsorted(kin.t_s, tt).clip(0, len(kin) - 1)]
        e = X[:, r] - ref
        out[key] = {"rate_rms_error_rad_s": np.sqrt((e ** 2).mean(0)).tolist(),
                    "rate_rms_z": np.sqrt(((e / S[:, r]) ** 2).mean(0)).tolist()}
    return out


REF_TERMS = ("temperature", "box_temperature")  # Eq. 20's bias terms evaluated at the reference temperature


def bias_at_reference(layout, body) -> np.ndarray | None:
    """(M, n) rows that map the state to Eq. 20's bias at T = T_b = t_ref_degC, HPT = 0.

    D_b alone is the bias extrapolated to 0 degC, as uncertain as the temperature coefficients
    times 20 degC; the bias at the reference temperature is what the sensor shows in operation.
    """
    if not layout.has("accel_bias_m_s2"):
        return None
    m = body.n_accel
    J = np.zeros((m, layout.n))
    J[np.arange(m), layout.slices["accel_bias_m_s2"].start + np.arange(m)] = 1.0
    t_ref = body.stack("t_ref_degC")
    for term in REF_TERMS:
        if layout.has(f"accel_term.{term}"):
            J[np.arange(m), layout.slices[f"accel_term.{term}"].start + np.arange(m)] = t_ref
    return J


def derived(layout, body, x: np.ndarray, P: np.ndarray) -> dict:
    """Derived estimates with their 1-sigma: accel_bias_at_ref_m_s2.<name> (see bias_at_reference)."""
    J = bias_at_reference(layout, body)
    if J is None:
        return {}
    v, s = J @ x, np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J, P, J), 0.0))
    return {"accel_bias_at_ref_m_s2": {n: {"value": float(v[j]), "sigma": float(s[j])}
                                       for j, n in enumerate(body.accel_names)}}


def external_torque(layout, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The external torque the state holds, N m, tank axes: torque_N_m plus the torque terms of the
    rate (their compiled terms), and its Jacobian (3, n) in x."""
    sl = layout.slices["torque_N_m"]
    tau, J = x[sl].copy(), np.zeros((3, layout.n))
    J[:, sl] = np.eye(3)
    w = x[layout.slices["rate_rad_s"]]
    g, dg = np.empty(3), np.empty((3, 3))
    for name in layout.torque_terms:
        if not fx.get(name).state_dependent:
            continue
        i = layout.index(f"torque_term.{name}")
        compiled.torque_term(compiled.TORQUE_KINDS.index(name), w, g, dg)
        tau += x[i] * g
        J[:, i] = g
        J[:, layout.slices["rate_rad_s"]] += x[i] * dg
    return tau, J


def hardware_truth(md: dict, names: tuple[str, ...], gyro_names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The true values of the misalignment and gyro-scale terms (sim/hardware.py's unit plus any
    declared effect of the same name), keyed by their state blocks; {} for a recording without them."""
    hw = md.get("hardware")
    if not hw:
        return {}
    out = {}
    for term in ("accel_misalignment", "accel_misalignment_2"):
        out[f"accel_term.{term}"] = np.array([hw["accel_misalignment_rad"][n][term] for n in names])
    gm = np.array(hw["gyro_misalignment_rad"])
    # Axis i's tilt toward the next tank axis is element (i, i+1), toward the previous (i, i+2), to first order.
    out["gyro_term.gyro_misalignment"] = np.array([gm[i, (i + 1) % 3] for i in range(3)])
    out["gyro_term.gyro_misalignment_2"] = np.array([gm[i, (i + 2) % 3] for i in range(3)])
    out["gyro_term.gyro_scale"] = np.array([hw["gyro_scale_error"][g] for g in gyro_names])
    for name, d in md.get("effects", {}).items():
        key = f"{d.get('target')}_term.{name}"
        if key in out:
            sensors = names if d.get("target") == "accel" else gyro_names
            mask = np.array([d.get("sensor") in (None, "", n) for n in sensors])
            out[key] = out[key] + d["value"] * mask
    return out


def truth_check(run, rec: Recording) -> dict:
    """Final estimate against the simulation truth: {error, sigma, z} per state (scoring only)."""
    md = rec.metadata("streamest.simulation") or {}
    truth = rec.read_truth(start_s=max(run.t_last - 2.0, 0.0))
    kin, st = truth.get("/truth/kinematics"), truth.get("/truth/state")
    L, x = run.model.layout, run.x
    sig = np.sqrt(np.maximum(np.diag(run.P), 0.0))
    names = run.body.accel_names
    ref: dict[str, np.ndarray] = {}
    if kin is not None and len(kin):
        ref["rate_rad_s"] = kin.rate_rad_s[np.searchsorted(kin.t_s, run.t_last).clip(0, len(kin) - 1)]
    if st is not None and len(st):
        ref["cm_m"] = st.cm_m[-1]
        ref["torque_N_m"] = st.torque_N_m[-1]  # external (leak, thrusters, effects); damping is its own state
    world = md.get("world") or {}
    if L.has("cm_spin_shift_m_per_rad2_s2") and "cm_spin_shift_m_per_rad2_s2" in world:
        # with the liquid's shift in the state, cm_m is the c.m. at zero spin (Fig. 7's law)
        ref["cm_m"] = np.array(world["cm_zero_spin_m"])
        ref["cm_spin_shift_m_per_rad2_s2"] = np.array(world["cm_spin_shift_m_per_rad2_s2"])
    if "accel_errors" in md:
        ref["accel_bias_m_s2"] = np.array([md["accel_errors"][n]["bias"] for n in names])
        ref["accel_scale"] = np.array([md["accel_errors"][n]["scale"] for n in names])
    if "inertia_kg_m2" in md:
        p = principal_axes(np.array(md["inertia_kg_m2"]))
        ref["inertia_ratios"] = p.moments_kg_m2[:2] / run.body.preflight_major_moment_kg_m2
        ref["inertia_axes_rad"] = axes_rotation(principal_axes(run.body.preflight_inertia_kg_m2).axes, p.axes)
    if "gyro_bias_rad_s" in md:
        ref["gyro_bias_rad_s"] = np.array(md["gyro_bias_rad_s"])
    ref.update(hardware_truth(md, names, tuple(run.body.gyro.names)))
    out = {}
    for name, value in ref.items():
        if not L.has(name):
            continue
        sl = L.slices[name]
        e = x[sl] - value
        out[name] = {"error": e.tolist(), "sigma": sig[sl].tolist(), "z": (e / sig[sl]).tolist()}
    if "torque_N_m" in out and any(fx.get(n).state_dependent for n in L.torque_terms):
        # The truth's torque is the whole external torque; the model carries a torque of the rate
        # as its own term, so the state's torque is compared with the truth plus that term.
        total, Jt = external_torque(L, x)
        e = total - ref["torque_N_m"]
        s = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Jt, run.P, Jt), 0.0))
        out["torque_N_m"] = {"error": e.tolist(), "sigma": s.tolist(), "z": (e / s).tolist(),
                             "with_terms": list(L.torque_terms)}
    J = bias_at_reference(L, run.body)
    if J is not None and "accel_errors" in md:
        t_ref = run.body.stack("t_ref_degC")
        ae = md["accel_errors"]
        true_ref = np.array([ae[n]["bias"] + sum(ae[n].get(tm, 0.0) for tm in REF_TERMS) * t_ref[j]
                             for j, n in enumerate(names)])
        e = J @ x - true_ref
        s = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J, run.P, J), 0.0))
        out["accel_bias_at_ref_m_s2"] = {"error": e.tolist(), "sigma": s.tolist(), "z": (e / s).tolist()}
    return out
