"""One campaign task, run where the engine puts it: simulate (or read) a pass, run the estimator
the spec names, score against the truth where the recording carries it. Returns a small strict
JSON dict (NaN and infinities as null); the pass itself stays in the task's temporary folder (or
where it was)."""

from __future__ import annotations

import tempfile
import time
import traceback
from pathlib import Path

from ... import effects as fx
from ...ekf.output import summary
from ...ekf.replay import replay
from ...interval_method.run import batch
from ...serialise import json_safe
from ...sim.simulator import build
from ...telemetry.mcap_io import Recording
from ..compare import compare
from ..consistency import drawn_world, nees_of
from ..diagnosis import diagnose, trace_pass
from ..diagnosis.run import model_for
from ..diagnosis.scoring import score, score_trace
from .spec import Task, expected_of, plugin_effects


def _recording(task: Task, tmp: Path) -> Path:
    """The task's pass: its recording, or a fresh simulation in tmp."""
    if task.recording:
        p = Path(task.recording)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: recording not found")
        return p

    world = drawn_world(task.seed, tmp) if task.draw_truth else None
    path = tmp / f"{task.case}_{task.seed}.mcap"
    plugins = plugin_effects(task.plugins)
    effects = [fx.parse_spec(e, plugins=plugins) for e in task.effects]
    build(task.scenario, seed=task.seed, effects=effects, hours=task.hours, world=world,
          ideal=task.ideal).run(path)
    return path


def _replay(task: Task, path: Path) -> dict:
    run = replay(path, task.model)
    rec = Recording(path)
    s = summary(run, rec)
    out = {"frames": s["frames"], "nis": s["nis"], "accepted": s["accepted"], "rejected": s["rejected"]}
    if rec.has_truth:
        L = run.model.layout
        out["truth_check"] = {k: {**v, "names": list(L.names[L.slices[k]]) if L.has(k) else
                                  [f"{k}.{n}" for n in run.body.accel_names]}
                              for k, v in s["truth_check"].items()}
        out["nees"] = nees_of(run, rec)
    return out


def _batch(task: Task, path: Path) -> dict:
    r = json_safe(batch([path], model=task.model))
    acc = {n: {k: v for k, v in a.items() if k in ("std_before_m_s2", "std_after_m_s2")}
           for n, a in r.get("accelerometers", {}).items()}
    return {"intervals": len(r.get("intervals", [])), "accelerometers": acc}


def _compare(task: Task, path: Path) -> dict:
    """EKF against batch (compare's consistency), and the batch's own errors against the truth
    (scoring only): the z of each inertia group's A/C, B/C and of each Eq. 20 scale factor."""
    r = json_safe(compare([path], model=task.model))
    c = r["consistency"]
    out = {"fraction_within_3sigma": c["fraction_within_3sigma"],
           "by_parameter": {k: v["fraction_within_3sigma"] for k, v in c["by_parameter"].items()}}
    seen: dict[str, dict] = {}
    for iv in r["intervals"]:
        for name, p in iv["params"].items():
            b = p.get("batch") or {}
            if p.get("truth") is None or b.get("value") is None or not b.get("sigma"):
                continue
            if name.startswith("inertia_ratios.") or name.startswith("accel_scale."):
                key = f"{name}@{b['value']!r}"  # one group (or one global value) once
                seen.setdefault(key, {"parameter": name, "spin_rad_s": iv["spin_rad_s"],
                                      "z": (b["value"] - p["truth"]) / b["sigma"]})
    out["batch_truth_z"] = list(seen.values())
    return out


def _true_effects(task: Task, path: Path) -> tuple[str, ...] | None:
    """The undeclared effects to score against: the task's, or a simulated recording's own (None: no truth)."""
    if not task.recording:
        return task.effects

    md = Recording(path).metadata("streamest.simulation")
    if not md:
        return None
    return tuple(f"{n}:{d['sensor']}={d['value']}" if fx.get(n).per_sensor else f"{n}={d['value']}"
                 for n, d in md.get("effects", {}).items() if d.get("target") in ("accel", "gyro"))


def _diagnose(task: Task, path: Path, tmp: Path) -> dict:
    # The campaign's pool has the cores: one worker per task.
    r = diagnose([path], tmp / "diagnose", None, model_for(task.model, path), ekf=True, workers=1)
    out = {"found": [{"path": f["path"], "effect": f["effect"], "sensors": f["sensors"]} for f in r["found"]],
           "before": r["before"], "after": r["after"],
           "detection_limit": {**r.get("ekf_path", {}).get("detection_limit", {}),
                               **{e: {"torque": v} for e, v in r.get("torque_path", {}).get("detection_limit", {}).items()}}}
    effects = _true_effects(task, path)
    if effects is not None:  # scoring only: the estimators never saw it
        out["score"] = score(r, effects)
        out["true_effects"] = list(effects)
    return out


def _trace(task: Task, path: Path) -> dict:
    """The residual tracer alone on the pass (diagnosis/trace_run.py), scored against the injected
    effects (and the plugin module's EXPECTED mechanisms) where the task simulated them."""
    r = trace_pass(path, model_for(task.model, path))
    keep = ("found", "not_carried", "proposals", "refused", "unexplained", "before", "after", "model_added",
            "truth_check_max_abs_z", "seconds")
    out = {k: r.get(k) for k in keep}
    out["tracer_seconds"] = out.pop("seconds")
    for key in ("found", "not_carried"):
        out[key] = [{k: f.get(k) for k in ("channel", "target", "signal", "family", "operator", "lag_s", "z",
                                            "coefficient", "path", "added")} for f in out[key] or []]
    out["unexplained"] = [{"channel": u["channel"], "path": u.get("path"), "misfit_p": (u.get("misfit") or {}).get("p"),
                           "allan_slope": ((u.get("signature") or {}).get("allan") or {}).get("slope")}
                          for u in out["unexplained"] or []]
    if not task.recording:  # scoring only: the estimators never saw it
        out["score"] = score_trace(out, task.effects, expected_of(task.plugins))
        out["true_effects"] = list(task.effects)
    return out


def run_task(task: Task, workdir: str | None = None) -> dict:
    """Run one task; never raises: a failure comes back as {"error", "traceback"}."""
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(dir=workdir, prefix="streamest-task-") as tmp:
            tmp = Path(tmp)
            path = _recording(task, tmp)
            if task.run == "replay":
                out = _replay(task, path)
            elif task.run == "batch":
                out = _batch(task, path)
            elif task.run == "compare":
                out = _compare(task, path)
            elif task.run == "trace":
                out = _trace(task, path)
            else:
                out = _diagnose(task, path, tmp)
    except Exception as exc:  # a failed task is reported, it does not stop the campaign
        return {"key": task.key, "label": task.label, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(), "seconds": time.perf_counter() - t0}
    out.update(key=task.key, label=task.label, seconds=time.perf_counter() - t0)
    return json_safe(out)

