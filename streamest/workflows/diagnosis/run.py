"""diagnose(): the loop on the batch residuals, the model file it writes, the EKF before and after
with that file, scored against the truth where the recording carries it, and the report."""

from __future__ import annotations

import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

from ... import effects as fx
from ...config.body import Body
from ...ekf.output import summary
from ...ekf.kernel_inputs import can_estimate
from ...ekf.replay import replay
from ...interval_method.run import NoIntervalsError, database
from ...interval_method.spin_torque import law_summary
from ...outputs import write_report
from ...report.diagnose_report import found_table, tracer_finding, unexplained_line
from ...serialise import json_safe
from ...spec.model_file import load_model
from ...telemetry.mcap_io import Recording
from . import ekf_path, loop, torque_path
from .model_file import write_model


def _ekf_summary(path, model) -> dict:
    run = replay(path, model)
    s = summary(run, Recording(path))
    out = {"nis": s["nis"], "innovation_rms": s["innovation_rms"], "model": str(model) if model else "built-in"}
    if "truth_check" in s:
        out["truth_check_max_abs_z"] = {k: max(abs(z) for z in v["z"]) for k, v in s["truth_check"].items()}
    return out


def _finding(f, path: str) -> dict:
    """A finding as JSON: its coefficients on the named sensors, every sensor's under all_sensors."""
    d = asdict(f)
    d["path"] = path
    d["all_sensors"] = d["coefficient"]
    d["coefficient"] = {s: d["all_sensors"][s] for s in f.sensors}
    d["sensor"] = ",".join(f.sensors)
    return d


def diagnose(paths: list[str | Path], output_dir: str | Path | None = None, body: Body | None = None,
             model: str | Path | None = None, progress: Callable[[str], None] | None = None,
             alpha: float = loop.ALPHA, ekf: bool = True, workers: int = 1) -> dict:
    """Find, name and add the effects the model lacks (batch path, then the EKF path); before/after;
    truth scoring; report when output_dir. ekf=False: the batch path only."""
    say = progress or (lambda _s: None)
    paths = [str(p) for p in paths]
    if "/mss/housekeeping" not in Recording(paths[0]).topics:
        # An imported log (no temperatures, no HPT, no bus voltage): the batch path's Eq. 20
        # intervals do not exist there; the EKF path alone, with the auxiliary channels as candidates.
        if len(paths) > 1:
            raise ValueError("diagnose: a log without housekeeping is diagnosed alone; give one recording")
        from .ekf_only import diagnose_ekf_only

        return diagnose_ekf_only(paths[0], output_dir, body, model, say, alpha, workers=workers)
    try:
        _passes, db, body = database(paths, body, say)
    except NoIntervalsError as exc:
        # A pass too short for the paper's intervals still has its EKF path (if the EKF was asked for).
        if not ekf or len(paths) > 1:
            raise
        from .ekf_only import diagnose_ekf_only

        say(f"{exc}; the EKF path alone")
        return diagnose_ekf_only(paths[0], output_dir, body, model, say, alpha,
                                 note=f"{exc}: no batch intervals; the EKF path alone", workers=workers)
    say(f"{len(db)} intervals; the loop on the batch residuals")
    r = loop.run(db, body, alpha)
    names = body.accel_names
    out: dict = {
        "sources": paths, "intervals": r.intervals, "found": [], "tried": r.tried,
        "before": {"residual_rms_m_s2": dict(zip(names, r.before.residual_std_per_accel_m_s2.tolist())),
                   "residual_std_m_s2": r.before.residual_std_m_s2},
        "after": {"residual_rms_m_s2": dict(zip(names, r.after.residual_std_per_accel_m_s2.tolist())),
                  "residual_std_m_s2": r.after.residual_std_m_s2},
    }
    say("the loop on the torque about the spin axis")

    tr = torque_path.run(_passes, db, body, alpha, tuple(n for n, _v in load_model(body, model).known_torque))
    out["before"]["torque_residual_rms_N_m"] = tr.before.residual_rms_N_m
    out["after"]["torque_residual_rms_N_m"] = tr.after.residual_rms_N_m
    out["torque_path"] = {"found": tr.found, "tried": tr.tried, "before": law_summary(tr.before),
                          "after": law_summary(tr.after), "leak_onset_s": tr.leak_onset_s,
                          "detection_limit": torque_path.detection_limits(tr, alpha)}
    rec = Recording(paths[0])
    truth = (rec.metadata("streamest.simulation") or {}).get("effects", {}) if rec.has_truth else None
    batch = {}
    for f in r.found:
        d = _finding(f, "batch")
        d["effect"] = f.effect or f"unregistered:{f.candidate}"
        d["evidence"] = (f"batch intervals: F = {f.F:.1f}, p = {f.p_value:.1e} < {f.threshold_p:.1e} (alpha / "
                         f"candidates); residual sum of squares down {f.rss_drop_fraction * 100:.1f} %; replicated on "
                         f"even and odd intervals (t {', '.join(f'{k} {v:+.1f}' for k, v in f.halves_t.items())})")
        batch[d["effect"]] = d
    od = Path(output_dir) if output_dir is not None else None
    if od is not None:
        od.mkdir(parents=True, exist_ok=True)
    out["batch_path"] = {"found": list(batch.values())}
    priors: dict = {}
    # The torque path's registry findings stand on the held-out intervals: neither estimator's
    # residuals can confirm a torque law (both free the torque), so there is no second opinion.
    # (a traced torque term is the tracer's: trace_pass adds it as an estimated torque term)
    torque_found = [dict(f, path="batch-torque") for f in tr.found
                    if not f["effect"].startswith("unregistered:") and not fx.traced.is_traced(f["effect"])]
    if not ekf:  # the batch path alone: its registry findings are the result
        out["found"] = [d for d in batch.values() if not d["effect"].startswith("unregistered:")]
    else:
        # The EKF path tests every candidate the EKF can carry, the batch path's findings among
        # them: a batch finding counts only where the EKF, a different estimator on the same
        # data, confirms it (the batch model's own misfit replicates on even and odd intervals).
        with tempfile.TemporaryDirectory() as tmp:
            say("the loop on the EKF: each candidate effect in its state")
            er = ekf_path.run(paths[0], body, model, alpha, say, Path(tmp) / "ekf", workers)
        priors = er.priors
        out["ekf_path"] = {"tried": er.tried, "detection_limit": er.detection_limit,
                           "realistic_magnitude": {e: abs(fx.get(e).default) for e in er.detection_limit}}
        for f in er.found:
            d = _finding(f, "ekf")
            d["evidence"] = (f"EKF with the effect in its state: chi2 = {f.chi2:.1f} on {f.dof} dof, p = {f.p_value:.1e} "
                             f"< {f.threshold_p:.1e} (alpha / candidates); replicated on each half of the pass alone "
                             f"(z {', '.join(f'{k} {v:+.1f}' for k, v in f.halves_z.items())})")
            if f.effect in batch and set(batch[f.effect]["sensors"]) & set(f.sensors):
                # Found on both: the batch's coefficients and sensors (the careful analysis: on
                # simulated passes the closer to the truth), the EKF's alongside.
                b = dict(batch[f.effect])
                b["path"] = "batch+ekf"
                b["evidence"] = b["evidence"] + "; confirmed by the " + d["evidence"]
                b["ekf_coefficient"] = d["all_sensors"]
                b["ekf_sensors"] = d["sensors"]
                d = b
            out["found"].append(d)
        confirmed = {d["effect"] for d in out["found"] if d["path"] == "batch+ekf"}
        out["unconfirmed"] = [{"effect": e, "sensor": d["sensor"], "evidence": d["evidence"],
                               "why": "a registry effect the EKF carries, not significant there on these sensors"}
                              for e, d in batch.items() if not e.startswith("unregistered:") and e not in confirmed]
        out["indications"] = [{"effect": e, "sensor": d["sensor"], "regressor": d["regressor"],
                               "coefficient": d["coefficient"], "evidence": d["evidence"],
                               "why": "no registry effect has this regressor: nothing the estimators can add; "
                                      "a lead for a new effect, or the batch model's own misfit"}
                              for e, d in batch.items() if e.startswith("unregistered:")]
    out["found"] += torque_found
    out.setdefault("indications", []).extend(
        {"effect": f["effect"], "sensor": f["sensor"], "regressor": f["regressor"], "coefficient": f["coefficient"],
         "evidence": f["evidence"], "why": "no registry torque effect has this regressor: a lead for a new effect"}
        for f in tr.found if f["effect"].startswith("unregistered:"))
    if truth is not None:
        out["truth_effects"] = truth
        for d in out["found"]:
            t = truth.get(d["effect"])
            if t is None:
                continue
            d["truth"] = {"sensor": t.get("sensor"), "value": t["value"]}
            for s, c in d["coefficient"].items():
                if t.get("sensor") in (None, "all", s):
                    c["z_truth"] = (c["value"] - t["value"]) / c["sigma"]
    added = [d["effect"] for d in out["found"] if can_estimate(d["effect"], body)]
    out["ekf_model_effects"] = added
    # A torque effect joins the model as a known torque law ([known_torque]), not as a state.
    known = {d["effect"]: d["coefficient"][torque_path.SENSOR]["value"] for d in out["found"]
             if d["path"] == "batch-torque"}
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
    with tempfile.TemporaryDirectory() as tmp:
        folder = od if od is not None else Path(tmp)
        model_out = write_model(model, added, folder / "model_registry.toml", priors, known)
        final_model = model_out
        if ekf:
            # The tracer: the residuals left with the registry's findings, against the signals.
            from .trace_run import trace_pass

            tp = trace_pass(paths[0], model_out, body, alpha, say,
                            batch=(_passes, db, body, [c[0] for c in r.intervals_used],
                                   [c[1] for c in r.intervals_used], fit_after),
                            torque=tr, out_model=folder / "model.toml")
            out["tracer"] = {k: v for k, v in tp.items() if k not in ("before", "after", "ekf_summaries")}
            out["tracer"]["ekf_before"], out["tracer"]["ekf_after"] = tp.get("before"), tp.get("after")
            out["found"] += [tracer_finding(f) for f in tp.get("found", []) if f.get("added")]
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
            say("EKF before and after, with the model file")
            # The tracer ran the EKF with the registry's model file and with its own: reused, and the
            # base model replayed only where the registry added something.
            ts = tp.get("ekf_summaries", {})
            same = not added and not known and "before" in ts
            out["ekf"] = {"before": ts["before"] if same else _ekf_summary(paths[0], model),
                          "after": ts.get("after") or _ekf_summary(paths[0], final_model)}
            out["ekf"]["before"]["model"] = str(model) if model else "built-in"
            out["ekf"]["after"]["model"] = str(final_model)
            for k in ("before", "after"):  # the EKF's side of before/after: NIS and innovation rms per sensor
                out[k]["nis"] = out["ekf"][k]["nis"]
                out[k]["innovation_rms_m_s2"] = {n: out["ekf"][k]["innovation_rms"][n] for n in names}
            if od is None:
                out["ekf"]["after"]["model"] = "the base model with: " + (
                    ", ".join([*out["ekf_model_effects"], *known]) or "nothing")
    if od is not None:
        raw = out
        return write_report(od, json_safe(out), "diagnose.json", {"report.md": markdown},
                            lambda: _figures(r, names, od) + _ekf_figures(raw, od) + _torque_figures(tr, od))
    return json_safe(out)


def _ekf_figures(out: dict, od: Path) -> list[str]:
    """Per EKF finding, its coefficient on every sensor with 1 sigma and the pass's detection limit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for f in (d for d in out["found"] if d["path"] == "ekf"):
        sens = list(f["all_sensors"])
        v = np.array([f["all_sensors"][s]["value"] for s in sens])
        sg = np.array([f["all_sensors"][s]["sigma"] for s in sens])
        lim = np.array([out["ekf_path"]["detection_limit"].get(f["effect"], {}).get(s, np.nan) for s in sens])
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        x = np.arange(len(sens))
        ax.errorbar(x, v, yerr=sg, fmt="o", label="estimate, 1 sigma (EKF with the effect)")
        ax.plot(x, lim, "k_", ms=14, label="detection limit (90 %)")
        ax.plot(x, -lim, "k_", ms=14)
        ax.axhline(0.0, color="grey", lw=0.6)
        ax.set_xticks(x, sens)
        unit = "kg m^2" if ekf_path.is_rotor(f["effect"]) else fx.get(f["effect"]).unit
        ax.set_ylabel(f"{f['effect']} ({unit})", fontsize=7)
        ax.set_title(f"{f['effect']}: found on {f['sensor']}", fontsize=8)
        ax.legend(fontsize=6)
        paths.append(_save(fig, od / f"fig_ekf_{f['effect'].replace(':', '_')}.png"))
    return paths


def _torque_figures(tr: torque_path.TorqueResult, od: Path) -> list[str]:
    """Per torque finding, the spin-axis torque's residual per interval against its regressor, before and after."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for f in tr.found:
        x = tr.pool[f["candidate"]].values
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        ax.plot(x, tr.before.residual_N_m * 1e6, "o", ms=3, label="before (constant and leak per bar)")
        ax.plot(x, tr.after.residual_N_m * 1e6, "o", ms=3, label="after")
        ax.set_xlabel(f["regressor"], fontsize=7)
        ax.set_ylabel("spin-axis torque residual per interval (1e-6 N m)", fontsize=7)
        ax.set_title(f"{f['effect']}", fontsize=8)
        ax.legend(fontsize=6)
        paths.append(_save(fig, od / f"fig_torque_{f['candidate']}.png"))
    return paths


def _save(fig, path: Path) -> str:
    """Write a figure and close it; its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _figures(r: loop.LoopResult, names, od: Path) -> list[str]:
    """Residual against regressor, before and after, for each finding's sensors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for f in r.found:
        x = r.pool[f.candidate].values
        fig, axes = plt.subplots(1, len(f.sensors), figsize=(4.2 * len(f.sensors), 3.2), squeeze=False)
        for ax, s in zip(axes[0], f.sensors):
            if s in names:
                m = list(names).index(s)
                xb, yb, ya = x[:, m], r.before.residuals_m_s2[:, m], r.after.residuals_m_s2[:, m]
                label = f"{s} interval residual (1e-6 m/s^2)"
            else:  # a gyro error shows in every accelerometer: their rms per interval
                xb = x[:, "xyz".index(s[-1].lower())] if s[-1].lower() in "xyz" else x[:, 0]
                yb = np.sqrt((r.before.residuals_m_s2 ** 2).mean(axis=1))
                ya = np.sqrt((r.after.residuals_m_s2 ** 2).mean(axis=1))
                label = "accelerometers' rms interval residual (1e-6 m/s^2)"
            ax.plot(xb, yb * 1e6, "o", ms=3, label="before")
            ax.plot(xb, ya * 1e6, "o", ms=3, label="after")
            ax.set_xlabel(f.regressor, fontsize=7)
            ax.set_ylabel(label, fontsize=7)
            ax.set_title(f"{f.candidate} on {s}", fontsize=8)
            ax.legend(fontsize=6)
        paths.append(_save(fig, od / f"fig_{f.candidate}.png"))
    return paths


def markdown(r: dict) -> str:
    """The report page."""
    L = [f"# Residual diagnosis: {', '.join(Path(s).name for s in r['sources'])}", "",
         f"{r['intervals']} batch intervals. Batch path: candidates F-tested in the joint Eq. 20 fit, Bonferroni "
         "over the candidates, replicated on even and odd intervals. EKF path: each registry effect the EKF can "
         "carry put in its state, its estimate chi-squared-tested, Bonferroni over the candidates, replicated on "
         "each half of the pass. A batch finding counts where the EKF confirms it. Torque path: the torque about "
         "the spin axis per interval against the torque law (constant and leak per bar), candidates F-tested, "
         "Bonferroni, replicated on even and odd intervals.", "", "## Found", ""]
    L += found_table(r["found"], path_column=True)
    for key, title in (("unconfirmed", "Batch findings the EKF did not confirm (not added)"),
                       ("indications", "Batch indications without a registry effect (not added)")):
        if r.get(key):
            L += ["", f"## {title}", "", "| effect | sensor | evidence | why |", "|---|---|---|---|"]
            L += [f"| {u['effect']} | {u['sensor']} | {u['evidence']} | {u['why']} |" for u in r[key]]
    if "tracer" in r:
        t = r["tracer"]
        L += ["", "## The tracer: residuals against the signals (effects/traced.py)", "",
              f"Candidates: {t['candidates']['accel_innovations']} signals per EKF channel, "
              f"{t['candidates']['batch_intervals']} per batch interval residual, {t['candidates']['torque']} for the "
              "spin-axis torque; a signal counts at p below alpha / (candidates x channels), its z calibrated by "
              "circular shifts, replicated on each half.", ""]
        L += [f"- {f['reading']} ({f['path']}, z {f['z']:+.1f}): " + ("added" if f["added"] else "not added")
              for f in t["found"]] or ["- Nothing traced."]
        L += [f"- not carried: {f['reading']} (z {f['z']:+.1f}): {f['why']}" for f in t.get("not_carried", [])]
        L += [f"- proposal: {p['why']}, density {p['density_per_sqrt_s']:.1e} per sqrt(s): "
              + ("accepted" if p["accepted"] else "not accepted") for p in t.get("proposals", [])]
        L += [f"- refused: {d['term']} on {d['channel']}: {d['why']}" for d in t.get("refused", [])]
        if t.get("estimates_moved"):
            L += ["", "Estimates that moved by more than 1 sigma with the tracer's terms:", "",
                  "| state | before | after | shift (sigma) |", "|---|---:|---:|---:|"]
            L += [f"| {k} | {v['before']:.4e} | {v['after']:.4e} | {v['shift_sigma']:+.1f} |"
                  for k, v in t["estimates_moved"].items()]
    if r.get("unexplained"):
        L += ["", "## Unexplained (significant, and no signal explains it)", ""]
        L += [f"- {unexplained_line(u)}" for u in r["unexplained"]]
    if r.get("ekf_path", {}).get("detection_limit"):
        lim = r["ekf_path"]["detection_limit"]
        L += ["", "## What this pass can reveal (EKF path, first round)", "",
              "The magnitude of each effect that the test finds nine times in ten, per sensor, against the "
              "registry's realistic magnitude: an effect below its limit is not findable in this pass, by this "
              "or any test of the same data.", "",
              "| effect | realistic | " + " | ".join(next(iter(lim.values()))) + " |",
              "|---|---:|" + "---:|" * len(next(iter(lim.values())))]
        for e, d in lim.items():
            L.append(f"| {e} | {r['ekf_path']['realistic_magnitude'][e]:.1e} | "
                     + " | ".join(f"{v:.1e}" for v in d.values()) + " |")
    L += ["", "## Residual rms per accelerometer (batch intervals, 1e-6 m/s^2)", "",
          "| | " + " | ".join(r["before"]["residual_rms_m_s2"]) + " |",
          "|---|" + "---:|" * len(r["before"]["residual_rms_m_s2"])]
    for k in ("before", "after"):
        L.append(f"| {k} | " + " | ".join(f"{v * 1e6:.2f}" for v in r[k]["residual_rms_m_s2"].values()) + " |")
    if "torque_path" in r:
        tp = r["torque_path"]
        L += ["", "## Torque about the spin axis (per interval, N m)", "",
              "| | residual rms | chi2 per dof |", "|---|---:|---:|"]
        L += [f"| {k} | {tp[k]['torque_residual_rms_N_m']:.3e} | {tp[k]['chi2_per_dof']:.2f} |" for k in ("before", "after")]
        if tp.get("detection_limit"):
            L += ["", "Found nine times in ten at: " + ", ".join(
                f"{e} {v:.1e} {fx.get(e).unit}" for e, v in tp["detection_limit"].items()) + "."]
    if "ekf" in r:
        added = [*r["ekf_model_effects"], *(f"{k} (known torque)" for k in r.get("model_known_torque", {}))]
        L += ["", "## EKF with the model file", "", f"Model file: `{Path(r['model_file']).name}` (added: "
              f"{', '.join(added) or 'nothing'}).", "",
              "| | " + " | ".join(r["ekf"]["before"]["nis"]) + " |", "|---|" + "---:|" * len(r["ekf"]["before"]["nis"])]
        for k in ("before", "after"):
            L.append(f"| NIS {k} | " + " | ".join(f"{v:.3f}" for v in r["ekf"][k]["nis"].values()) + " |")
        for k in ("before", "after"):
            L.append(f"| innovation rms {k} (1e-6 m/s^2, rad/s) | " + " | ".join(
                f"{v * 1e6:.3f}" for v in r["ekf"][k]["innovation_rms"].values()) + " |")
        if "truth_check_max_abs_z" in r["ekf"]["before"]:
            L += ["", "| largest abs z against the truth | before | after |", "|---|---:|---:|"]
            for k, v in r["ekf"]["before"]["truth_check_max_abs_z"].items():
                L.append(f"| {k} | {v:.1f} | {r['ekf']['after']['truth_check_max_abs_z'].get(k, float('nan')):.1f} |")
    L += ["", "## Figures", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in r.get("outputs", {}).get("figures", [])]
    return "\n".join(L) + "\n"


def model_for(model: str | Path | None, recording: str | Path, body=None) -> str | Path | None:
    """The model file given, else the one the body names (the recording's own body unless one is given)."""
    if model is not None:
        return model
    return (body if body is not None else Recording(recording).body()).model_file
