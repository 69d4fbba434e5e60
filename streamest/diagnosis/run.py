"""diagnose(): the loop on the batch residuals, the model file it writes, the EKF before and after
with that file, scored against the truth where the recording carries it, and the report."""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

from ..config.body import Body
from ..config.builtin import builtin_path
from ..ekf.replay import can_estimate
from ..interval_method.run import database
from ..report.batch_report import json_safe
from ..telemetry.mcap_io import Recording
from . import loop


def write_model(base: str | Path | None, effects: list[str], out: Path) -> Path:
    """The EKF model file `base` (None: the built-in) with `effects` added to its accel_terms."""
    src = Path(base) if base is not None else builtin_path("filter.toml")
    text = src.read_text()
    terms = list(tomllib.loads(text)["state"].get("accel_terms", []))
    terms += [e for e in effects if e not in terms]
    new = "accel_terms = [" + ", ".join(f'"{t}"' for t in terms) + "]"
    text, n = re.subn(r"(?m)^accel_terms\s*=\s*\[[^\]]*\]", new, text, count=1)
    if n == 0:
        text = text.replace("[state]\n", f"[state]\n{new}\n", 1)
    out.write_text(f"# Written by streamest diagnose from {src.name}: added {', '.join(effects) or 'nothing'}.\n" + text)
    return out


def _ekf_summary(path, model) -> dict:
    from ..ekf.output import summary
    from ..ekf.replay import replay

    run = replay(path, model)
    s = summary(run, Recording(path))
    out = {"nis": s["nis"], "model": str(model) if model else "built-in"}
    if "truth_check" in s:
        out["truth_check_max_abs_z"] = {k: max(abs(z) for z in v["z"]) for k, v in s["truth_check"].items()}
    return out


def diagnose(paths: list[str | Path], output_dir: str | Path | None = None, body: Body | None = None,
             model: str | Path | None = None, progress: Callable[[str], None] | None = None,
             alpha: float = loop.ALPHA, ekf: bool = True) -> dict:
    """Find, name and add the effects the model lacks; before/after; truth scoring; report when output_dir."""
    say = progress or (lambda _s: None)
    paths = [str(p) for p in paths]
    _passes, db, body = database(paths, body, say)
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
    rec = Recording(paths[0])
    truth = (rec.metadata("streamest.simulation") or {}).get("effects", {}) if rec.has_truth else None
    for f in r.found:
        d = asdict(f)
        d["all_sensors"] = d["coefficient"]
        d["coefficient"] = {s: d["all_sensors"][s] for s in f.sensors}
        d["sensor"] = ",".join(f.sensors)
        d["effect"] = f.effect or f"unregistered:{f.candidate}"
        d["evidence"] = (f"F = {f.F:.1f}, p = {f.p_value:.1e} < {f.threshold_p:.1e} (alpha / candidates); residual "
                         f"sum of squares down {f.rss_drop_fraction * 100:.1f} %; replicated on even and odd intervals "
                         f"(t {', '.join(f'{k} {v:+.1f}' for k, v in f.halves_t.items())})")
        if truth is not None and f.effect in truth:
            t = truth[f.effect]
            d["truth"] = {"sensor": t.get("sensor"), "value": t["value"]}
            for s in f.sensors:
                if t.get("sensor") in (None, "all", s):
                    c = d["coefficient"][s]
                    c["z_truth"] = (c["value"] - t["value"]) / c["sigma"]
        out["found"].append(d)
    if truth is not None:
        out["truth_effects"] = truth
    added = [f.effect for f in r.found if f.effect and can_estimate(f.effect, body)]
    out["ekf_model_effects"] = added
    out["batch_only"] = [d["effect"] for d in out["found"] if d["effect"] not in added]
    if output_dir is not None:
        od = Path(output_dir)
        od.mkdir(parents=True, exist_ok=True)
        model_out = write_model(model, added, od / "model.toml")
        out["model_file"] = str(model_out)
        if ekf:
            say("EKF before and after, with the model file")
            out["ekf"] = {"before": _ekf_summary(paths[0], model), "after": _ekf_summary(paths[0], model_out)}
        figs = _figures(r, names, od)
        out = json_safe(out)
        out["outputs"] = {"json": str(od / "diagnose.json"), "report": str(od / "report.md"), "figures": figs}
        (od / "diagnose.json").write_text(json.dumps(out, indent=1, allow_nan=False))
        (od / "report.md").write_text(markdown(out))
        return out
    return json_safe(out)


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
        fig.tight_layout()
        p = od / f"fig_{f.candidate}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
    return paths


def markdown(r: dict) -> str:
    """The report page."""
    L = [f"# Residual diagnosis: {', '.join(Path(s).name for s in r['sources'])}", "",
         f"{r['intervals']} batch intervals. Candidates F-tested in the joint Eq. 20 fit, Bonferroni over the "
         "candidates, replicated on even and odd intervals.", "", "## Found", ""]
    if r["found"]:
        L += ["| effect | sensor | regressor | coefficient | sigma | evidence |", "|---|---|---|---:|---:|---|"]
        for f in r["found"]:
            for s, c in f["coefficient"].items():
                L.append(f"| {f['effect']} | {s} | {f['regressor']} | {c['value']:.4e} | {c['sigma']:.2e} | "
                         f"{f['evidence']} |")
    else:
        L.append("Nothing significant.")
    L += ["", "## Residual rms per accelerometer (batch intervals, 1e-6 m/s^2)", "",
          "| | " + " | ".join(r["before"]["residual_rms_m_s2"]) + " |",
          "|---|" + "---:|" * len(r["before"]["residual_rms_m_s2"])]
    for k in ("before", "after"):
        L.append(f"| {k} | " + " | ".join(f"{v * 1e6:.2f}" for v in r[k]["residual_rms_m_s2"].values()) + " |")
    if "ekf" in r:
        L += ["", "## EKF with the model file", "", f"Model file: `{Path(r['model_file']).name}` (added: "
              f"{', '.join(r['ekf_model_effects']) or 'nothing'}; batch only: {', '.join(r['batch_only']) or 'none'}).", "",
              "| | " + " | ".join(r["ekf"]["before"]["nis"]) + " |", "|---|" + "---:|" * len(r["ekf"]["before"]["nis"])]
        for k in ("before", "after"):
            L.append(f"| NIS {k} | " + " | ".join(f"{v:.2f}" for v in r["ekf"][k]["nis"].values()) + " |")
        if "truth_check_max_abs_z" in r["ekf"]["before"]:
            L += ["", "| largest abs z against the truth | before | after |", "|---|---:|---:|"]
            for k, v in r["ekf"]["before"]["truth_check_max_abs_z"].items():
                L.append(f"| {k} | {v:.1f} | {r['ekf']['after']['truth_check_max_abs_z'].get(k, float('nan')):.1f} |")
    L += ["", "## Figures", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in r.get("outputs", {}).get("figures", [])]
    return "\n".join(L) + "\n"
