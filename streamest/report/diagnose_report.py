"""The diagnosis' page and figures: report.md, diagnose.json and PNGs, rendered from diagnose's results.

The results (workflows/diagnosis/run.py) are JSON-ready, and carry the figures' data in memory
under "_plots" (each batch finding's regressor and the intervals' residuals before and after, each
torque finding's, the EKF findings' units), never written to the JSON.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import effects as fx
from ..outputs import write_report
from ..serialise import json_safe
from ..workflows.diagnosis.fit_check import UNEXPLAINED_NIS
from .plotting import plt, save


def found_table(found: list[dict], path_column: bool, sensor_label: str = "sensor") -> list[str]:
    """The markdown rows of the findings: effect, sensor (or component), regressor, coefficient, sigma, evidence."""
    if not found:
        return ["Nothing significant."]
    head = (["path"] if path_column else []) + ["effect", sensor_label, "regressor", "coefficient", "sigma", "evidence"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * (len(head) - 3) + "---:|---:|---|"]
    for f in found:
        for s, c in f["coefficient"].items():
            cells = ([f["path"]] if path_column else []) + [f["effect"], s, f["regressor"], f"{c['value']:.4e}",
                                                            f"{c['sigma']:.2e}", f["evidence"]]
            rows.append("| " + " | ".join(cells) + " |")
        if "rotor" in f:
            ro = f["rotor"]
            rows += ["", f"Internal rotor on `{ro['channel']}`: J_r = {ro['inertia_kg_m2']:.4e} kg m^2 about "
                     f"[{', '.join(f'{v:+.4f}' for v in ro['axis'])}] (body axes).", ""]
    return rows


def unexplained_line(u: dict) -> str:
    """One line for an unexplained misfit: channel, how significant, and its signature."""
    sig = u.get("signature")
    if not isinstance(sig, dict):
        return f"{u['channel']}: {sig}"
    m = u.get("misfit") or {}
    parts = [f"misfit p = {m['p']:.1e}" if "p" in m else "",
             f"chi2/dof {m['chi2_per_dof']:.1f}" if "chi2_per_dof" in m else ""]
    if sig.get("spectrum_peak_period_s"):
        parts.append(f"spectrum peak {sig['spectrum_peak_period_s']:.0f} s "
                     f"({sig.get('spectrum_peak_per_revolution') or 0:.2f} per revolution)")
    if "per_revolution_1_amplitude" in sig:
        parts.append(f"once per revolution {sig['per_revolution_1_amplitude']:.1e} (R2 {sig['per_revolution_1_r2']:.2f})")
    if "when" in sig:
        parts.append(f"largest at {sig['when']['largest_minute_at_s']:.0f} s, quarters {sig['when']['quarters_share']}")
    if "quarters_share" in sig:
        parts.append(f"quarters {sig['quarters_share']}")
    if "lag1_autocorrelation" in sig:
        parts.append(f"neighbouring intervals' correlation {sig['lag1_autocorrelation']:+.2f}")
    a = sig.get("allan") or {}
    if a.get("slope") is not None:
        parts.append(f"Allan slope {a['slope']:+.2f} (white -0.5, random walk +0.5)")
    w = sig.get("random_walk") or {}
    if w.get("replicated"):
        parts.append(f"wanders on each half (p {w['halves_p'][0]:.0e}, {w['halves_p'][1]:.0e}): "
                     f"a random walk of {w['density_per_sqrt_s']:.1e} per sqrt(s)?")
    where = f" ({u['path']})" if u.get("path") else ""
    return f"{u['channel']}{where}: " + ", ".join(p for p in parts if p)


def batch_figures(plots: list[dict], names: list[str], od: Path) -> list[str]:
    """Residual against regressor, before and after, for each batch finding's sensors."""
    paths = []
    for f in plots:
        x, before, after = f["x"], f["before"], f["after"]
        fig, axes = plt.subplots(1, len(f["sensors"]), figsize=(4.2 * len(f["sensors"]), 3.2), squeeze=False)
        for ax, s in zip(axes[0], f["sensors"]):
            if s in names:
                m = list(names).index(s)
                xb, yb, ya = x[:, m], before[:, m], after[:, m]
                label = f"{s} interval residual (1e-6 m/s^2)"
            else:  # a gyro error shows in every accelerometer: their rms per interval
                xb = x[:, "xyz".index(s[-1].lower())] if s[-1].lower() in "xyz" else x[:, 0]
                yb = np.sqrt((before ** 2).mean(axis=1))
                ya = np.sqrt((after ** 2).mean(axis=1))
                label = "accelerometers' rms interval residual (1e-6 m/s^2)"
            ax.plot(xb, yb * 1e6, "o", ms=3, label="before")
            ax.plot(xb, ya * 1e6, "o", ms=3, label="after")
            ax.set_xlabel(f["regressor"], fontsize=7)
            ax.set_ylabel(label, fontsize=7)
            ax.set_title(f"{f['candidate']} on {s}", fontsize=8)
            ax.legend(fontsize=6)
        paths.append(save(fig, od / f"fig_{f['candidate']}.png"))
    return paths


def ekf_figures(out: dict, od: Path) -> list[str]:
    """Per EKF finding, its coefficient on every sensor with 1 sigma and the pass's detection limit."""
    units = out["_plots"]["units"]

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
        unit = units[f["effect"]]
        ax.set_ylabel(f"{f['effect']} ({unit})", fontsize=7)
        ax.set_title(f"{f['effect']}: found on {f['sensor']}", fontsize=8)
        ax.legend(fontsize=6)
        paths.append(save(fig, od / f"fig_ekf_{f['effect'].replace(':', '_')}.png"))
    return paths


def torque_figures(plots: list[dict], od: Path) -> list[str]:
    """Per torque finding, the spin-axis torque's residual per interval against its regressor, before and after."""
    paths = []
    for f in plots:
        x = f["x"]
        fig, ax = plt.subplots(figsize=(5.0, 3.2))
        ax.plot(x, f["before"] * 1e6, "o", ms=3, label="before (constant and leak per bar)")
        ax.plot(x, f["after"] * 1e6, "o", ms=3, label="after")
        ax.set_xlabel(f["regressor"], fontsize=7)
        ax.set_ylabel("spin-axis torque residual per interval (1e-6 N m)", fontsize=7)
        ax.set_title(f"{f['effect']}", fontsize=8)
        ax.legend(fontsize=6)
        paths.append(save(fig, od / f"fig_torque_{f['candidate']}.png"))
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


def figures(r: dict, od: Path) -> list[str]:
    """The page's figures from the results (their "_plots")."""
    pl = r["_plots"]
    return (batch_figures(pl["batch"], pl["accel_names"], od) + ekf_figures(r, od)
            + torque_figures(pl["torque"], od))


def write(r: dict, output_dir: str | Path) -> dict:
    """diagnose.json (the results without their "_" keys), report.md and the figures in output_dir: the
    JSON-ready results with their outputs."""
    od = Path(output_dir)
    od.mkdir(parents=True, exist_ok=True)
    page = markdown_ekf_only if r.get("paths") == ["ekf"] else markdown
    return write_report(od, json_safe({k: v for k, v in r.items() if not k.startswith("_")}), "diagnose.json",
                        {"report.md": page}, lambda: figures(r, od))
