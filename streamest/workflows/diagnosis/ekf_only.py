"""diagnose() on a recording without housekeeping (an imported log): the EKF path alone.

No temperatures, HPT or bus voltage means no batch intervals and no Eq. 20 regressors: the
candidates are the registry's state effects and an internal rotor on each auxiliary channel
(ekf_path), the model file gets what is found, and the EKF runs before and after with it.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ...config.body import Body
from ...ekf.output import summary
from ...ekf.replay import replay
from ...outputs import write_report
from ...report.diagnose_report import found_table
from ...serialise import json_safe
from ...telemetry.mcap_io import Recording
from . import ekf_path, loop
from .model_file import write_model
from .run import _ekf_figures, _finding


def _estimates(path: str, model) -> dict:
    """The EKF's summary with its final estimates (inertia, c.m., rotor) for the before/after table;
    {"diverged": reason} where the filter with this model loses the data."""
    try:
        s = summary(replay(path, model), Recording(path))
    except FloatingPointError as exc:
        return {"diverged": str(exc), "model": str(model) if model else "built-in"}
    keep = ("cm_m", "inertia_ratios", "inertia_axes_rad", "rotor_momentum_kg_m2", "accel_bias_m_s2", "gyro_bias_rad_s")
    return {"nis": s["nis"], "innovation_rms": s["innovation_rms"],
            "innovation_rms_offered": s["innovation_rms_offered"], "rejected": s["rejected"],
            "accepted": s["accepted"], "final": {k: v for k, v in s["final"].items() if k in keep},
            "model": str(model) if model else "built-in", "window_s": s.get("window_s")}


UNEXPLAINED_NIS = 3.0  # a sensor's mean NIS above this after the loop is a misfit nothing found explains


def mean_nis(e: dict) -> float:
    """The mean over the sensors of a replay's NIS (inf where the filter diverged)."""
    return float(np.mean(list(e["nis"].values()))) if "nis" in e else float("inf")


def worse(after: dict, before: dict, nis_tol: float = 0.0, rms_tol: float = 0.0) -> str:
    """Why the model after fits worse than the one before ("" if it does not): it diverges, its mean
    NIS is higher (by more than nis_tol), or its innovations are larger (the geometric mean of the
    sensors' rms over every update offered, gated ones too, by more than the fraction rms_tol: the
    accepted ones alone reward a model that gets its worst innovations gated out). Estimates
    without innovation_rms_offered are compared on the accepted rms: the tracer's (trace_run),
    whose tolerances were set on it."""
    if "diverged" in after:
        return f"the filter with it diverges ({after['diverged']})"
    if "diverged" in before:
        return ""
    if mean_nis(after) > mean_nis(before) + nis_tol:
        return f"it raises the mean NIS from {mean_nis(before):.2f} to {mean_nis(after):.2f}"
    lr = lambda e: float(np.mean(np.log([max(v, 1e-300) for v in e.get("innovation_rms_offered", e["innovation_rms"]).values()])))  # noqa: E731
    if lr(after) > lr(before) + np.log1p(rms_tol):
        return f"it raises the innovations (rms x {np.exp(lr(after) - lr(before)):.3f})"
    return ""


def unexplained(e: dict) -> list[dict]:
    """The sensors whose NIS stays above UNEXPLAINED_NIS with the final model: misfits no candidate explains."""
    if "diverged" in e:
        return [{"channel": "all", "signature": f"the filter diverges: {e['diverged']}"}]
    return [{"channel": n, "nis": v, "innovation_rms": e["innovation_rms"][n],
             "signature": f"NIS {v:.1f} (consistent: 1), innovation rms {e['innovation_rms'][n]:.4g}"}
            for n, v in e["nis"].items() if v > UNEXPLAINED_NIS]


NO_HOUSEKEEPING = "no housekeeping in this recording: no batch intervals; the EKF path alone"


def diagnose_ekf_only(path: str, output_dir: str | Path | None, body: Body | None, model, say,
                      alpha: float = loop.ALPHA, note: str = NO_HOUSEKEEPING, workers: int = 1) -> dict:
    """The loop on the EKF alone (a log without housekeeping): candidates, the model file, before/after."""
    rec = Recording(path)
    body = body or rec.body()
    od = Path(output_dir) if output_dir is not None else None
    if od is not None:
        od.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        say("the loop on the EKF: each candidate effect in its state")
        er = ekf_path.run(path, body, model, alpha, say, Path(tmp) / "ekf", workers)
    out: dict = {"sources": [path], "intervals": 0, "paths": ["ekf"],
                 "note": note,
                 "found": [], "ekf_path": {"tried": er.tried, "detection_limit": er.detection_limit,
                                           "realistic_magnitude": {e: ekf_path.realistic(e, model)
                                                                   for e in er.detection_limit}}}
    for f in er.found:
        d = _finding(f, "ekf")
        d["evidence"] = (f"EKF with the effect in its state: chi2 = {f.chi2:.1f} on {f.dof} dof, p = {f.p_value:.1e} "
                         f"< {f.threshold_p:.1e} (alpha / candidates); replicated on each half of the window alone "
                         f"(z {', '.join(f'{k} {v:+.1f}' for k, v in f.halves_z.items())})")
        if ekf_path.is_rotor(f.effect):
            k = np.array([f.coefficient[a]["value"] for a in ekf_path.ROTOR_AXES])
            d["rotor"] = {"channel": f.effect[len(ekf_path.ROTOR):], "inertia_kg_m2": float(np.linalg.norm(k)),
                          "axis": (k / np.linalg.norm(k)).tolist()}
        out["found"].append(d)
    with tempfile.TemporaryDirectory() as tmp:
        say("EKF before and after, with the model file")
        before = _estimates(path, model)
        # Never worse, step by step: each found effect, in the order found, must make the model
        # file fit no worse than the one without it (the found effects' priors differ from those
        # tested, and an effect found after the rotor can spoil it while the whole still beats the
        # rigid model: on a resampled throw a cross-axis tilt after the rotor took the mean NIS
        # from 1.25 to 1.97). One that fits worse is dropped and reported; the next is tried on
        # the model kept so far.
        out["refused"] = []
        kept, after, found = [], before, out["found"]
        out["found"] = []
        for d in found:
            trial = write_model(model, [*kept, d["effect"]], Path(tmp) / f"model_step{len(kept) + 1}.toml", er.priors)
            with_it = _estimates(path, trial)
            why = worse(with_it, after)
            if why:
                say(f"EKF path: {d['effect']} dropped: with it the model file fits worse ({why})")
                out["refused"].append({"effect": d["effect"], "reason": why, "coefficient": d["coefficient"]})
                continue
            kept.append(d["effect"])
            out["found"].append(d)
            after = with_it
        model_out = write_model(model, kept, (od if od is not None else Path(tmp)) / "model.toml", er.priors)
        out["ekf_model_effects"] = kept
        if od is not None:
            out["model_file"] = str(model_out)
        out["ekf"] = {"before": before, "after": after}
    out["unexplained"] = unexplained(after)
    accel = list(body.accel_names)
    for k in ("before", "after"):
        e = out["ekf"][k]
        out[k] = ({"diverged": e["diverged"]} if "diverged" in e else
                  {"residual_rms_m_s2": {n: e["innovation_rms"][n] for n in accel}, "nis": e["nis"],
                   "innovation_rms": e["innovation_rms"], "rejected": e["rejected"]})
    if od is not None:
        raw = out
        return write_report(od, json_safe(out), "diagnose.json", {"report.md": markdown_ekf_only},
                            lambda: _ekf_figures(raw, od))
    return json_safe(out)


def markdown_ekf_only(r: dict) -> str:
    """The report page of a diagnosis on the EKF alone."""
    sensors = list(next((r[k]["nis"] for k in ("before", "after") if "nis" in r[k]), {}))
    L = [f"# Residual diagnosis: {Path(r['sources'][0]).name}", "", r["note"] + ". Each candidate in the EKF's "
         "state, its estimate chi-squared-tested, Bonferroni over the candidates, replicated on each half of the "
         "window.", "", "## Found", ""]
    L += found_table(r["found"], path_column=False, sensor_label="component")
    L += ["", "## Tried (round by round)", "", "| round | effect | chi2 | dof | p |", "|---:|---|---:|---:|---:|"]
    for i, rnd in enumerate(r["ekf_path"]["tried"], start=1):
        L += [f"| {i} | {t['effect']} | diverged | | |" if t.get("diverged") else
              f"| {i} | {t['effect']} | {t['chi2']:.1f} | {t['dof']} | {t['p']:.1e} |" for t in rnd]
    for d in r.get("refused", []):
        L += ["", f"Not added: {d['effect']}, significant, but {d['reason']} (the model file fits worse with it)."]
    L += ["", "## Unexplained", ""]
    L += [f"- {u['channel']}: {u['signature']}" for u in r.get("unexplained", [])] or [
        f"Nothing: every sensor's NIS is within {UNEXPLAINED_NIS} with the final model."]
    L += ["", "## Before and after (EKF)", ""]
    for k in ("before", "after"):
        if "diverged" in r[k]:
            L.append(f"The filter {k} diverges: {r[k]['diverged']}")
    L += ["", "| | " + " | ".join(sensors) + " |", "|---|" + "---:|" * len(sensors)]
    cell = lambda k, key, f: ["diverged"] * len(sensors) if "diverged" in r[k] else [f(r[k][key][s]) for s in sensors]  # noqa: E731
    for k in ("before", "after"):
        L.append(f"| NIS {k} | " + " | ".join(cell(k, "nis", lambda v: f"{v:.2f}")) + " |")
    for k in ("before", "after"):
        L.append(f"| innovation rms {k} (m/s^2, rad/s) | " + " | ".join(cell(k, "innovation_rms", lambda v: f"{v:.4f}")) + " |")
    for k in ("before", "after"):
        L.append(f"| rejected by the gate {k} | " + " | ".join(cell(k, "rejected", str)) + " |")
    L += ["", "| estimate | before | after |", "|---|---|---|"]
    for name in r["ekf"]["after"].get("final", r["ekf"]["before"].get("final", {})):
        def fmt(e):
            v = e.get("final", {}).get(name)
            if v is None:
                return "-"
            if "value" in v:
                return ", ".join(f"{a:.4g}" for a in v["value"]) + " (+- " + ", ".join(f"{a:.2g}" for a in v["sigma"]) + ")"
            return ", ".join(f"{n} {c['value']:.4g} +- {c['sigma']:.2g}" for n, c in v.items())
        L.append(f"| {name} | {fmt(r['ekf']['before'])} | {fmt(r['ekf']['after'])} |")
    L += ["", "## Figures", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in r.get("outputs", {}).get("figures", [])]
    return "\n".join(L) + "\n"
