"""diagnose(): one loop over the evidence paths, stage by stage; the model file it writes; the EKF
before and after with that file, scored against the truth where the recording carries it.

    registry   paths/batch_intervals, paths/torque_law, paths/ekf_state: the registry's effects (and
               the leads, and the torque law's signals); conclusions.confirmed, the model file
               model_registry.toml, the batch re-fit with what was added
    signals    paths/interval_signals, paths/innovations: the dictionary's signals on what is left;
               verify.add_traced, the model file model.toml; what stays significant, unexplained

A pass without batch intervals (an imported log, a pass too short) has the EKF's state path
alone, its findings added one by one where they fit no worse (verify.accept_in_order).

The result is a dictionary (JSON-ready, its "_plots" the figures' data); the page and figures are
report/diagnose_report.py's, written by the API.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ... import effects as fx
from ...config.body import Body
from ...ekf.kernel_inputs import can_estimate
from ...interval_method import global_fit
from ...interval_method.calibrate import calibrate
from ...interval_method.run import NoIntervalsError
from ...interval_method.spin_torque import law_summary
from ...serialise import json_safe
from ...spec.model_file import load_model
from ...telemetry.mcap_io import Recording
from . import conclusions, verify
from .evidence import ALPHA, Evidence, PassContext
from .fit_check import ekf_summary, model_label, moved, summary_of, unexplained_nis
from .model_file import ROTOR, write_model
from .paths import PATHS
from .paths.ekf_state import is_rotor, realistic, ROTOR_AXES
from .paths.torque_law import SENSOR, TorqueLawPath, detection_limits


def gather(p: PassContext, stage: str, model) -> dict[str, Evidence]:
    """The one loop: every evidence path of the stage that applies to the pass, in order, with the model file."""
    for path in PATHS:
        if path.stage == stage and path.applies(p):
            p.evidence[path.name] = path.gather(p, model)
    return {k: v for k, v in p.evidence.items() if v.stage == stage}


def diagnose(paths: list[str | Path], output_dir: str | Path | None = None, body: Body | None = None,
             model: str | Path | None = None, progress: Callable[[str], None] | None = None,
             alpha: float = ALPHA, ekf: bool = True, workers: int = 1) -> dict:
    """Find, name and add the effects the model lacks; before/after; truth scoring. ekf=False: the batch
    paths only. output_dir receives the model files (model.toml, model_registry.toml)."""
    p = PassContext.open(paths, body, model, alpha, ekf, workers, progress)
    od = Path(output_dir) if output_dir is not None else None
    gather(p, "registry", model)
    if not p.has_intervals:
        return _ekf_alone(p, od)
    if od is not None:
        od.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        folder = od if od is not None else Path(tmp)
        out, plots, model_out, fit_after = _registry_stage(p, folder)
        r = p.evidence["batch"].result
        p.batch_fit = ([c[0] for c in r.intervals_used], [c[1] for c in r.intervals_used], fit_after)
        added, known = out["ekf_model_effects"], out["model_known_torque"]
        final_model = model_out
        if ekf:
            tp = _signals_stage(p, model_out, folder / "model.toml")
            out["tracer"] = {k: v for k, v in tp.items() if k not in ("before", "after", "ekf_summaries")}
            out["tracer"]["ekf_before"], out["tracer"]["ekf_after"] = tp.get("before"), tp.get("after")
            out["found"] += [conclusions.tracer_finding(f) for f in tp.get("found", []) if f.get("added")]
            out["unexplained"] = tp.get("unexplained", [])
            if tp.get("model_added"):
                final_model = folder / "model.toml"
            out["ekf_model_effects"] = added + [t for t in tp.get("model_added", []) if fx.traced.is_traced(t)]
        if od is not None:
            if final_model == model_out:
                (od / "model.toml").write_text(model_out.read_text())
                final_model = od / "model.toml"
            out["model_file"] = str(final_model)
        if ekf:
            p.say("EKF before and after, with the model file")
            # The tracer ran the EKF with the registry's model file and with its own: reused, and the
            # base model replayed only where the registry added something.
            ts = tp.get("ekf_summaries", {})
            same = not added and not known and "before" in ts
            out["ekf"] = {"before": ts["before"] if same else ekf_summary(p.path, model),
                          "after": ts.get("after") or ekf_summary(p.path, final_model)}
            out["ekf"]["before"]["model"] = model_label(model)
            out["ekf"]["after"]["model"] = str(final_model)
            for k in ("before", "after"):  # the EKF's side of before/after: NIS and innovation rms per sensor
                out[k]["nis"] = out["ekf"][k]["nis"]
                out[k]["innovation_rms_m_s2"] = {n: out["ekf"][k]["innovation_rms"][n] for n in p.body.accel_names}
            if od is None:
                out["ekf"]["after"]["model"] = "the base model with: " + (
                    ", ".join([*out["ekf_model_effects"], *known]) or "nothing")
    res = json_safe(out)
    res["_plots"] = plots
    return res


def _registry_stage(p: PassContext, folder: Path) -> tuple[dict, dict, Path, global_fit.GlobalFit]:
    """The registry stage's conclusions: (the results so far, the figures' data, the model file with
    what it added (model_registry.toml in folder), the batch fit with it)."""
    body, names = p.body, p.body.accel_names
    r, tr = p.evidence["batch"].result, p.evidence["batch-torque"].result
    out: dict = {
        "sources": p.paths, "intervals": r.intervals, "found": [], "tried": r.tried,
        "before": {"residual_rms_m_s2": dict(zip(names, r.before.residual_std_per_accel_m_s2.tolist())),
                   "residual_std_m_s2": r.before.residual_std_m_s2},
        "after": {"residual_rms_m_s2": dict(zip(names, r.after.residual_std_per_accel_m_s2.tolist())),
                  "residual_std_m_s2": r.after.residual_std_m_s2},
    }
    out["before"]["torque_residual_rms_N_m"] = tr.before.residual_rms_N_m
    out["after"]["torque_residual_rms_N_m"] = tr.after.residual_rms_N_m
    out["torque_path"] = {"found": tr.found, "tried": tr.tried, "before": law_summary(tr.before),
                          "after": law_summary(tr.after), "leak_onset_s": tr.leak_onset_s,
                          "detection_limit": detection_limits(tr, p.alpha)}
    rec = Recording(p.path)
    truth = (rec.metadata("streamest.simulation") or {}).get("effects", {}) if rec.has_truth else None
    batch = conclusions.batch_findings(r)
    out["batch_path"] = {"found": list(batch.values())}
    priors: dict = {}
    torque_found, torque_leads = conclusions.torque_findings(tr)
    if "ekf" not in p.evidence:  # the batch paths alone: their registry findings are the result
        out["found"] = [d for d in batch.values() if not d["effect"].startswith("unregistered:")]
    else:
        er = p.evidence["ekf"].result
        priors = er.priors
        out["ekf_path"] = {"tried": er.tried, "detection_limit": er.detection_limit,
                           "realistic_magnitude": {e: abs(fx.get(e).default) for e in er.detection_limit}}
        out["found"], out["unconfirmed"], out["indications"] = conclusions.confirmed(batch, er)
    out["found"] += torque_found
    out.setdefault("indications", []).extend(torque_leads)
    if truth is not None:
        out["truth_effects"] = truth
        conclusions.truth_scores(out["found"], truth)
    added = [d["effect"] for d in out["found"] if can_estimate(d["effect"], body)]
    out["ekf_model_effects"] = added
    # A torque effect joins the model as a known torque law ([known_torque]), not as a state.
    known = {d["effect"]: d["coefficient"][SENSOR]["value"] for d in out["found"] if d["path"] == "batch-torque"}
    out["model_known_torque"] = known
    # The batch path re-run with the effects added (and nothing else): its residuals after.
    fit_after = r.after
    try:
        final, not_carried = r.refit(body, added)
        fit_after = final
        out["after"]["residual_rms_m_s2"] = dict(zip(names, final.residual_std_per_accel_m_s2.tolist()))
        out["after"]["residual_std_m_s2"] = final.residual_std_m_s2
        if not_carried:
            out["after"]["batch_not_carried"] = not_carried
    except ValueError as exc:
        out["after"]["batch_refit_failed"] = str(exc)
    model_out = write_model(p.model, added, folder / "model_registry.toml", priors, known)
    plots = {"accel_names": list(names), "gyro_names": list(body.gyro.names),
             "batch": [{"candidate": f.candidate, "regressor": f.regressor, "sensors": f.sensors,
                        "x": r.pool[f.candidate].values, "before": r.before.residuals_m_s2,
                        "after": r.after.residuals_m_s2} for f in r.found],
             "torque": [{"candidate": f["candidate"], "effect": f["effect"], "regressor": f["regressor"],
                         "x": tr.pool[f["candidate"]].values, "before": tr.before.residual_N_m,
                         "after": tr.after.residual_N_m} for f in tr.found],
             "units": {d["effect"]: _unit(d["effect"]) for d in out["found"] if d["path"] == "ekf"}}
    return out, plots, model_out, fit_after


def _unit(effect: str) -> str:
    """The unit of an effect's coefficient (a rotor's k: kg m^2)."""
    return "kg m^2" if is_rotor(effect) else fx.get(effect).unit


def interval_fit(batch: tuple, body: Body) -> tuple[list, list, global_fit.GlobalFit]:
    """(iterated intervals, their Eq. 18 solutions, the joint Eq. 20 fit) of the batch database."""
    _passes, db, body = batch
    cal = calibrate(db, body)
    chosen = [(iv, s) for iv, s in zip(db, cal.solutions) if s.iterated and np.all(np.isfinite(iv.temperature_degC))]
    ivs, sols = [c[0] for c in chosen], [c[1] for c in chosen]
    return ivs, sols, global_fit.fit(ivs, body)


def trace_pass(path: str | Path, model: str | Path | None = None, body: Body | None = None, alpha: float = ALPHA,
               progress: Callable[[str], None] | None = None, out_model: Path | None = None) -> dict:
    """The signals stage alone on one pass with a model file (None: the built-in): what the tracer
    finds, the model file with it (out_model, else a temporary one), before and after, what it
    refused, what stays unexplained."""
    p = PassContext.open([path], body, model, alpha, True, 1, progress)
    if not p.has_intervals:
        raise NoIntervalsError(p.no_intervals)
    p.batch_fit = interval_fit(p.batch, p.body)
    tmp = tempfile.TemporaryDirectory()
    try:
        return _signals_stage(p, model, out_model if out_model is not None else Path(tmp.name) / "model.toml",
                              keep=out_model is not None)
    finally:
        tmp.cleanup()


def _signals_stage(p: PassContext, model, target: Path, keep: bool = True) -> dict:
    """The signals stage: its paths, then the traced terms and walks verified into the model file at target."""
    t0 = time.perf_counter()
    gather(p, "signals", model)
    if "batch-torque" not in p.evidence:  # the stage alone: the torque law with the model's torques declared
        p.evidence["batch-torque"] = TorqueLawPath().gather(p, model)
    ti, tr = p.evidence["batch-intervals"].result, p.evidence["batch-torque"].result
    ie = p.evidence["ekf-innovations"].result
    run0, est0, te = ie.run, ie.estimates, ie.trace
    if run0 is None:
        return {"diverged": est0["diverged"], "found": [], "unexplained": [
            {"channel": "all", "signature": f"the filter diverges with the base model: {est0['diverged']}"}]}
    body = p.body
    found = ti.found + te.found + conclusions.traced_torque_findings(tr)
    # One term per signal: the strongest finding carries it (all sensors' coefficients are estimated).
    terms: dict[str, dict] = {}
    not_carried = []
    for f in sorted(found, key=lambda f: -abs(f["z"])):
        if f["target"] == "gyro":
            not_carried.append({**f, "why": "the EKF has no telemetry gyro terms: reported, not added"})
            continue
        terms.setdefault(f["term"], f)
    L = load_model(body, model).layout
    v = verify.add_traced(p.path, model, body, p.alpha, p.say, list(terms.values()), est0, run0, te, target, L)
    unexplained = [{**u, "path": "ekf-innovations"} for u in v.current.unexplained]
    unexplained += conclusions.batch_unexplained(ti, v.used)
    tu = conclusions.torque_unexplained(tr)
    if tu is not None and not any(f["channel"] == "torque" for f in v.used):
        unexplained.append(tu)
    for u in unexplained:
        u.setdefault("why", "significant misfit that no signal of the dictionary explains")
    est = v.est
    out = {
        "found": [{**f, "added": any(a is f for a in v.used)} for f in terms.values()],
        "not_carried": not_carried,
        "proposals": [{**q, "accepted": any(a is q for a in v.used)} for q in v.proposals],
        "refused": v.refused,
        "unexplained": unexplained,
        "candidates": {"accel_innovations": te.candidates, "batch_intervals": ti.candidates,
                       "torque": len(tr.pool)},
        "threshold_p": {"innovations": te.threshold_p, "intervals": ti.threshold_p},
        "channels": {c.channel: {"rms_before": c.rms_before, "rms_after": c.rms_after, "misfit": c.misfit_after,
                                 "tried": c.tried[:1]} for c in te.channels},
        "before": {k: est0[k] for k in ("nis", "innovation_rms")},
        "after": {k: est[k] for k in ("nis", "innovation_rms")} if "nis" in est else est,
        "estimates_moved": moved(est0, est) if v.used else {},
        "model_file": str(target) if keep else None,
        "model_added": [verify.brief(a)["term"] for a in v.used],
    }
    out["ekf_summaries"] = {"before": summary_of(est0, model), "after": summary_of(est, target if v.used else model)}
    if "truth_check" in est0:
        out["truth_check_max_abs_z"] = {k: {"before": max(abs(z) for z in est0["truth_check"][k]["z"]),
                                            "after": max(abs(z) for z in est["truth_check"][k]["z"])
                                            if k in est.get("truth_check", {}) else None}
                                        for k in est0["truth_check"]}
    out["seconds"] = time.perf_counter() - t0
    return out


def _ekf_alone(p: PassContext, od: Path | None) -> dict:
    """A pass without batch intervals: the EKF's state path alone, its findings added one by one where they fit
    no worse; what stays above the NIS limit, unexplained."""
    path, model = p.path, p.model
    body = p.body or Recording(path).body()
    if od is not None:
        od.mkdir(parents=True, exist_ok=True)
    er = p.evidence["ekf"].result
    out: dict = {"sources": [path], "intervals": 0, "paths": ["ekf"], "note": p.no_intervals,
                 "found": [], "ekf_path": {"tried": er.tried, "detection_limit": er.detection_limit,
                                           "realistic_magnitude": {e: realistic(e, model) for e in er.detection_limit}}}
    for f in er.found:
        d = conclusions.ekf_finding(f, "window")
        if is_rotor(f.effect):
            k = np.array([f.coefficient[a]["value"] for a in ROTOR_AXES])
            d["rotor"] = {"channel": f.effect[len(ROTOR):], "inertia_kg_m2": float(np.linalg.norm(k)),
                          "axis": (k / np.linalg.norm(k)).tolist()}
        out["found"].append(d)
    with tempfile.TemporaryDirectory() as tmp:
        p.say("EKF before and after, with the model file")
        found, out["refused"], kept, before, after = verify.accept_in_order(path, model, out["found"], er.priors,
                                                                            Path(tmp), p.say)
        out["found"] = found
        model_out = write_model(model, kept, (od if od is not None else Path(tmp)) / "model.toml", er.priors)
        out["ekf_model_effects"] = kept
        if od is not None:
            out["model_file"] = str(model_out)
        out["ekf"] = {"before": before, "after": after}
    out["unexplained"] = unexplained_nis(after)
    accel = list(body.accel_names)
    for k in ("before", "after"):
        e = out["ekf"][k]
        out[k] = ({"diverged": e["diverged"]} if "diverged" in e else
                  {"residual_rms_m_s2": {n: e["innovation_rms"][n] for n in accel}, "nis": e["nis"],
                   "innovation_rms": e["innovation_rms"], "rejected": e["rejected"]})
    res = json_safe(out)
    res["_plots"] = {"units": {d["effect"]: _unit(d["effect"]) for d in found}, "accel_names": accel,
                     "gyro_names": list(body.gyro.names), "batch": [], "torque": []}
    return res


def model_for(model: str | Path | None, recording: str | Path, body=None) -> str | Path | None:
    """The model file given, else the one the body names (the recording's own body unless one is given)."""
    if model is not None:
        return model
    return (body if body is not None else Recording(recording).body()).model_file
