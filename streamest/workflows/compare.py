"""Recursive against batch: the EKF (filtered), its RTS smoother and the paper's interval method,
interval by interval, on the same recordings; differences in units of the combined sigma; errors
against the simulation truth where the recording carries it (scoring only). One JSON, one
Markdown page, PNG figures.

Per batch interval and parameter: the batch estimate with its standard error (rate: gyro mean
less the fitted gyro bias; c.m.: the fitted c.m. curve at the interval's spin; bias and scale:
Eq. 20's global coefficients; A/C, B/C and torque: the interval's inertia group), the EKF and
smoother traces averaged over the interval with their mean sigma (the estimates are strongly
correlated in time, so averaging does not shrink the sigma), and z = (EKF - batch) /
sqrt(sigma_EKF^2 + sigma_batch^2). Both use the same data, so that combined sigma is an upper
bound on the sigma of the difference: |z| > 3 is a real disagreement.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..config.body import Body
from ..ekf.output import OBSERVED_FRACTION
from ..ekf.replay import replay
from ..interval_method.run import batch
from ..model.inertia import principal_axes
from ..outputs import write_report
from ..serialise import json_safe
from ..telemetry.mcap_io import Recording

Z_LIMIT = 3.0


@dataclass(frozen=True)
class Param:
    """One compared parameter: its name, its EKF block and element, and its unit."""

    name: str
    block: str
    element: int
    unit: str
    group: str


def parameters(accel_names: tuple[str, ...]) -> list[Param]:
    """Every compared parameter, in report order."""
    out = [Param(f"rate_rad_s[{c}]", "rate_rad_s", i, "rad/s", "rate") for i, c in enumerate("xyz")]
    out += [Param(f"cm_m[{c}]", "cm_m", i, "m", "c.m.") for i, c in enumerate("xyz")]
    out += [Param(f"accel_bias_m_s2.{n}", "accel_bias_m_s2", i, "m/s^2", "bias") for i, n in enumerate(accel_names)]
    out += [Param(f"accel_scale.{n}", "accel_scale", i, "1", "scale") for i, n in enumerate(accel_names)]
    out += [Param("inertia_ratios.A_over_C", "inertia_ratios", 0, "1", "inertia"),
            Param("inertia_ratios.B_over_C", "inertia_ratios", 1, "1", "inertia")]
    out += [Param(f"torque_N_m[{c}]", "torque_N_m", i, "N m", "torque") for i, c in enumerate("xyz")]
    return out


def _batch_values(b: dict, row: dict) -> dict[str, tuple[float, float]]:
    """The batch estimate (value, standard error) of every parameter at one interval."""
    out: dict[str, tuple[float, float]] = {}
    if "rate_rad_s" in row:
        for i, c in enumerate("xyz"):
            out[f"rate_rad_s[{c}]"] = (row["rate_rad_s"][i], row["rate_sigma_rad_s"][i])
            out[f"cm_m[{c}]"] = (row["cm_curve_m"][i], row["cm_curve_sigma_m"][i])
    for n, a in b["accelerometers"].items():
        co = a["coefficients"]
        if co["bias"]["determined"] and co["bias"]["stderr"] is not None:
            out[f"accel_bias_m_s2.{n}"] = (co["bias"]["value"], co["bias"]["stderr"])
            out[f"accel_scale.{n}"] = (co["scale"]["value"], co["scale"]["stderr"])
    C = b["inertia"]["C_fixed_kg_m2"]
    for g in b["inertia"]["groups"]:
        # A group of one interval has no spread, so no standard error: not compared.
        if row["index"] not in g.get("interval_indices", []) or (g.get("intervals") or 0) < 2:
            continue
        pm, se = g.get("principal_moments_kg_m2"), g.get("principal_moments_stderr_kg_m2")
        if pm is not None and se is not None and min(se[:2]) > 0:
            out["inertia_ratios.A_over_C"] = (pm[0] / C, se[0] / C)
            out["inertia_ratios.B_over_C"] = (pm[1] / C, se[1] / C)
        if g.get("torque_N_m") is not None and g.get("J_kg_m2") is not None:
            Q = principal_axes(np.array(g["J_kg_m2"])).axes
            tau = Q @ np.array(g["torque_N_m"])
            # The group's spread over its intervals, as a standard error of their weighted mean.
            se_p = np.array(g["torque_std_N_m"]) / np.sqrt(max(g.get("effective_intervals", 1.0), 1.0))
            se_t = np.sqrt((Q ** 2) @ se_p ** 2)
            for i, c in enumerate("xyz"):
                if se_t[i] > 0:
                    out[f"torque_N_m[{c}]"] = (float(tau[i]), float(se_t[i]))
    return out


def _trace_mean(t: np.ndarray, X: np.ndarray, S: np.ndarray, t0: float, t1: float, j: int) -> tuple[float, float] | None:
    s = (t >= t0) & (t <= t1)
    if not s.any():
        return None
    return float(X[s, j].mean()), float(S[s, j].mean())


def _truth(rec: Recording, body, t0: float, t1: float) -> dict[str, float]:
    """Interval means of the true parameters (scoring only)."""
    md = rec.metadata("streamest.simulation") or {}
    tr = rec.read_truth(t0, t1 + 1e-9)
    out: dict[str, float] = {}
    kin, st = tr.get("/truth/kinematics"), tr.get("/truth/state")
    if kin is not None and len(kin):
        for i, c in enumerate("xyz"):
            out[f"rate_rad_s[{c}]"] = float(kin.rate_rad_s[:, i].mean())
    if st is not None and len(st):
        for i, c in enumerate("xyz"):
            out[f"cm_m[{c}]"] = float(st.cm_m[:, i].mean())
            out[f"torque_N_m[{c}]"] = float(st.torque_N_m[:, i].mean())
    for n, e in (md.get("accel_errors") or {}).items():
        out[f"accel_bias_m_s2.{n}"] = e["bias"]
        out[f"accel_scale.{n}"] = e["scale"]
    if "inertia_kg_m2" in md:
        pm = principal_axes(np.array(md["inertia_kg_m2"])).moments_kg_m2
        out["inertia_ratios.A_over_C"] = float(pm[0] / body.preflight_major_moment_kg_m2)
        out["inertia_ratios.B_over_C"] = float(pm[1] / body.preflight_major_moment_kg_m2)
    return out


def _note(p: Param, e: dict, row: dict, ekf_prior: float) -> str:
    """Why a pair disagrees, from what is known at that interval (or 'not explained')."""
    why = []
    if "truth" in e:  # simulated data: which side is off (scoring only)
        zb = (e["batch"]["value"] - e["truth"]) / e["batch"]["sigma"] if e["batch"]["sigma"] > 0 else np.inf
        ze = (e["ekf"]["value"] - e["truth"]) / e["ekf"]["sigma"] if e["ekf"]["sigma"] > 0 else np.inf
        if abs(zb) > Z_LIMIT:
            why.append(f"the batch estimate is {zb:+.1f} of its sigma off the truth (the EKF {ze:+.1f})")
        elif abs(ze) > Z_LIMIT:
            why.append(f"the EKF estimate is {ze:+.1f} of its sigma off the truth (the batch {zb:+.1f})")
    if e["ekf"]["sigma"] > OBSERVED_FRACTION * ekf_prior:
        why.append("the EKF has not yet observed it (sigma above half its prior)")
    if p.group == "c.m." and row["rate_magnitude_rad_s"] < 0.06:
        why.append(f"slow spin ({row['rate_magnitude_rad_s']:.3f} rad/s): the c.m. is weakly seen (1 mm = "
                   f"{row['rate_magnitude_rad_s'] ** 2 * 1e-3:.1e} m/s^2)")
    if p.group == "torque" and row.get("hpt_bar", 0.0) > 1.0:
        why.append("the leak torque varies with HPT within the group")
    if p.group in ("bias", "scale") and row["start_s"] - e.get("run_start_s", 0.0) < 1800:
        why.append("early in the pass: the EKF's estimate is still converging while the batch one uses the whole pass")
    return "; ".join(why) if why else "not explained"


def compare(paths: list[str | Path], body: Body | None = None, model: str | Path | None = None,
            progress: Callable[[str], None] | None = None, batch_result: dict | None = None,
            runs: dict | None = None) -> dict:
    """EKF, smoother and batch on the same recordings, interval by interval: the results dictionary.

    batch_result (the batch's JSON-safe results) and runs (recording -> smoothed EkfRun) are taken
    as given when a caller has them already for these recordings and this model (the demo)."""
    say = progress or (lambda _s: None)
    if batch_result is None:
        say("batch: the paper's interval method")
    b = batch_result if batch_result is not None else json_safe(batch([str(p) for p in paths], body))
    runs = dict(runs or {})
    for p in paths:
        if str(p) not in runs:
            say(f"EKF and smoother over {p}")
            runs[str(p)] = replay(p, model, body, smooth=True)
    any_run = next(iter(runs.values()))
    L = any_run.model.layout
    params = parameters(tuple(any_run.body.accel_names))
    rows_out, pairs, pairs_sm = [], [], []
    nees = {"batch": [], "ekf": [], "smoother": []}
    for row in b["intervals"]:
        run = runs[row["source"]]
        rec = Recording(row["source"])
        t = np.concatenate(run.trace_t)
        X, S = np.concatenate(run.trace_x), np.concatenate(run.trace_sig)
        sm = run.smoothed
        bv = _batch_values(b, row)
        truth = _truth(rec, run.body, row["start_s"], row["end_s"]) if rec.has_truth else {}
        entry = {"index": row["index"], "source": row["source"], "start_s": row["start_s"], "end_s": row["end_s"],
                 "spin_rad_s": row["rate_magnitude_rad_s"], "params": {}}
        e2 = {"batch": [], "ekf": [], "smoother": []}
        for p in params:
            if p.name not in bv or not L.has(p.block):
                continue
            j = L.slices[p.block].start + p.element
            f = _trace_mean(t, X, S, row["start_s"], row["end_s"], j)
            s = _trace_mean(sm.t, sm.x, sm.sigma, row["start_s"], row["end_s"], j)
            if f is None or s is None:
                continue
            bval, bsig = bv[p.name]
            e = {"batch": {"value": bval, "sigma": bsig}, "ekf": {"value": f[0], "sigma": f[1]},
                 "smoother": {"value": s[0], "sigma": s[1]},
                 "z_ekf_batch": (f[0] - bval) / np.hypot(f[1], bsig),
                 "z_smoother_batch": (s[0] - bval) / np.hypot(s[1], bsig), "run_start_s": float(t[0])}
            if p.name in truth:
                tv = truth[p.name]
                e["truth"] = tv
                e["error"] = {"batch": bval - tv, "ekf": f[0] - tv, "smoother": s[0] - tv}
                for k, (v, sg) in (("batch", (bval, bsig)), ("ekf", f), ("smoother", s)):
                    if sg > 0:
                        e2[k].append(((v - tv) / sg) ** 2)
            if abs(e["z_ekf_batch"]) > Z_LIMIT:
                e["note"] = _note(p, e, row, L.initial_sigma[j])
            del e["run_start_s"]
            entry["params"][p.name] = e
            pairs.append((p, e, entry))
            pairs_sm.append(abs(e["z_smoother_batch"]) <= Z_LIMIT)
        for k in nees:
            if e2[k]:
                nees[k].append((float(np.sum(e2[k])), len(e2[k])))
        rows_out.append(entry)
    within = [abs(e["z_ekf_batch"]) <= Z_LIMIT for _p, e, _r in pairs]
    by_group: dict[str, dict] = {}
    for p, e, _r in pairs:
        g = by_group.setdefault(p.group, {"pairs": 0, "within_3sigma": 0, "max_abs_z": 0.0, "z": []})
        g["pairs"] += 1
        g["within_3sigma"] += int(abs(e["z_ekf_batch"]) <= Z_LIMIT)
        g["max_abs_z"] = max(g["max_abs_z"], abs(e["z_ekf_batch"]))
        g["z"].append(e["z_ekf_batch"])
    for g in by_group.values():
        g["fraction_within_3sigma"] = g["within_3sigma"] / max(g["pairs"], 1)
        g["median_abs_z"] = float(np.median(np.abs(g.pop("z"))))
    worst = sorted(pairs, key=lambda q: -abs(q[1]["z_ekf_batch"]))
    out = {
        "sources": [str(p) for p in paths],
        "intervals": rows_out,
        "consistency": {
            "pairs": len(pairs), "within_3sigma": int(sum(within)),
            "fraction_within_3sigma": float(np.mean(within)) if within else None,
            "smoother_fraction_within_3sigma": float(np.mean(pairs_sm)) if pairs_sm else None,
            "by_parameter": by_group,
            "larger": [{"interval": r["index"], "start_s": r["start_s"], "parameter": p.name,
                        "z": e["z_ekf_batch"], "note": e.get("note", "")}
                       for p, e, r in worst if abs(e["z_ekf_batch"]) > Z_LIMIT],
        },
        "batch_summary": {"intervals": b["counts"]["intervals"], "iterated": b["counts"]["iterated"]},
    }
    if any(nees.values()):
        out["nees"] = {k: {"mean_per_interval": float(np.mean([v for v, _ in x])) if x else None,
                           "dof_per_interval": float(np.mean([d for _, d in x])) if x else None,
                           "kind": "diagonal (the three estimators' cross-correlations are not all known)"}
                       for k, x in nees.items()}
        errs = {}
        for p in params:
            vals = [r["params"][p.name]["error"] for r in rows_out if p.name in r["params"] and "error" in r["params"][p.name]]
            if vals:
                errs[p.name] = {k: float(np.sqrt(np.mean([v[k] ** 2 for v in vals]))) for k in ("batch", "ekf", "smoother")}
        out["rms_error_against_truth"] = errs
    out["_traces"] = {src: run for src, run in runs.items()}
    return out


def _fmt(v: float, unit: str) -> str:
    return f"{v:.4f}" if unit == "1" and abs(v) > 0.1 else f"{v:.3e}"


def markdown(r: dict, figures: list[str]) -> str:
    """The report page."""
    c = r["consistency"]
    L = [f"# Recursive against batch: {', '.join(Path(s).name for s in r['sources'])}", "",
         f"{r['batch_summary']['intervals']} batch intervals; {c['pairs']} interval/parameter pairs. "
         f"EKF against batch: **{c['within_3sigma']} of {c['pairs']} ({c['fraction_within_3sigma'] * 100:.1f} %) "
         f"within 3 combined sigma**; smoother against batch: {c['smoother_fraction_within_3sigma'] * 100:.1f} %.", "",
         "Combined sigma = sqrt(sigma_EKF^2 + sigma_batch^2): both estimators use the same data, so this bounds "
         "the sigma of their difference from above.", "",
         "## Consistency by parameter", "",
         "| parameter | pairs | within 3 sigma | fraction | median abs z | max abs z |",
         "|---|---:|---:|---:|---:|---:|"]
    for g, v in c["by_parameter"].items():
        L.append(f"| {g} | {v['pairs']} | {v['within_3sigma']} | {v['fraction_within_3sigma']:.3f} | "
                 f"{v['median_abs_z']:.2f} | {v['max_abs_z']:.2f} |")
    L += ["", "## Differences beyond 3 sigma", ""]
    if c["larger"]:
        L += ["| interval | start s | parameter | z | why |", "|---:|---:|---|---:|---|"]
        for x in c["larger"][:40]:
            L.append(f"| {x['interval']} | {x['start_s']:.0f} | {x['parameter']} | {x['z']:+.2f} | {x['note']} |")
        if len(c["larger"]) > 40:
            L.append(f"| ... | | {len(c['larger']) - 40} more in compare.json | | |")
    else:
        L.append("None.")
    if "nees" in r:
        L += ["", "## Against the simulation truth (scoring only)", "",
              "| estimator | mean NEES per interval | dof |", "|---|---:|---:|"]
        for k, v in r["nees"].items():
            if v["mean_per_interval"] is not None:
                L.append(f"| {k} | {v['mean_per_interval']:.2f} | {v['dof_per_interval']:.1f} |")
        L += ["", "NEES is diagonal (per-parameter z^2 summed), since the three estimators' cross-correlations are "
                  "not all known.", "", "| parameter | rms error batch | EKF | smoother |", "|---|---:|---:|---:|"]
        for n, v in r["rms_error_against_truth"].items():
            L.append(f"| {n} | {v['batch']:.3e} | {v['ekf']:.3e} | {v['smoother']:.3e} |")
    L += ["", "## Interval by interval (rate, c.m., inertia ratios)", "",
          "| interval | start s | spin rad/s | parameter | batch | EKF | smoother | z EKF | z smoother |",
          "|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
    for row in r["intervals"]:
        for n, e in row["params"].items():
            if not (n.startswith("rate") or n.startswith("cm") or n.startswith("inertia")):
                continue
            u = "1" if n.startswith("inertia") else "x"
            L.append(f"| {row['index']} | {row['start_s']:.0f} | {row['spin_rad_s']:.3f} | {n} | "
                     f"{_fmt(e['batch']['value'], u)} +- {e['batch']['sigma']:.1e} | "
                     f"{_fmt(e['ekf']['value'], u)} +- {e['ekf']['sigma']:.1e} | "
                     f"{_fmt(e['smoother']['value'], u)} +- {e['smoother']['sigma']:.1e} | "
                     f"{e['z_ekf_batch']:+.2f} | {e['z_smoother_batch']:+.2f} |")
    L += ["", "Bias, scale and torque for every interval are in compare.json.", "", "## Figures", ""]
    L += [f"![{Path(f).stem}]({Path(f).name})" for f in figures]
    return "\n".join(L) + "\n"


def figures(r: dict, out: Path, params: list[Param]) -> list[Path]:
    """Time series (EKF and smoother with 1-sigma bands, batch interval points) and z histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = r["_traces"]
    paths = []
    groups = [("fig_rate_cm", [p for p in params if p.group in ("rate", "c.m.")], 3),
              ("fig_bias_scale", [p for p in params if p.group in ("bias", "scale")], 6),
              ("fig_inertia_torque", [p for p in params if p.group in ("inertia", "torque")], 3)]
    for name, ps, ncol in groups:
        nrow = int(np.ceil(len(ps) / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.6 * nrow), squeeze=False)
        for ax, p in zip(axes.flat, ps):
            for src, run in runs.items():
                L = run.model.layout
                if not L.has(p.block):
                    continue
                j = L.slices[p.block].start + p.element
                t = np.concatenate(run.trace_t)
                X, S = np.concatenate(run.trace_x), np.concatenate(run.trace_sig)
                k = max(1, len(t) // 4000)
                ax.plot(t[::k] / 3600, X[::k, j], lw=0.6, color="C0", label="EKF")
                ax.fill_between(t[::k] / 3600, X[::k, j] - S[::k, j], X[::k, j] + S[::k, j], color="C0", alpha=0.2)
                sm = run.smoothed
                ax.plot(sm.t[::k] / 3600, sm.x[::k, j], lw=0.6, color="C1", label="smoother")
                ax.fill_between(sm.t[::k] / 3600, sm.x[::k, j] - sm.sigma[::k, j], sm.x[::k, j] + sm.sigma[::k, j],
                                color="C1", alpha=0.2)
            pts = [(0.5 * (row["start_s"] + row["end_s"]), row["params"][p.name]["batch"]) for row in r["intervals"]
                   if p.name in row["params"]]
            if pts:
                tt = np.array([q[0] for q in pts]) / 3600
                ax.errorbar(tt, [q[1]["value"] for q in pts], yerr=[q[1]["sigma"] for q in pts], fmt="o", ms=2.5,
                            color="k", lw=0.7, label="batch")
                vals = np.array([q[1]["value"] for q in pts])
                span = np.ptp(vals) + 4 * np.median([q[1]["sigma"] for q in pts]) + 1e-12
                ax.set_ylim(vals.min() - span, vals.max() + span)
            ax.set_title(p.name, fontsize=8)
            ax.set_xlabel("t (h)", fontsize=7)
            ax.tick_params(labelsize=6)
        for ax in list(axes.flat)[len(ps):]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=6)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    fig, axes = plt.subplots(1, 6, figsize=(18, 2.8))
    for ax, g in zip(axes, ("rate", "c.m.", "bias", "scale", "inertia", "torque")):
        ze = [row["params"][p.name]["z_ekf_batch"] for row in r["intervals"] for p in params
              if p.group == g and p.name in row["params"]]
        zs = [row["params"][p.name]["z_smoother_batch"] for row in r["intervals"] for p in params
              if p.group == g and p.name in row["params"]]
        if ze:
            bins = np.linspace(-6, 6, 25)
            ax.hist(np.clip(ze, -6, 6), bins=bins, alpha=0.6, label="EKF - batch")
            ax.hist(np.clip(zs, -6, 6), bins=bins, alpha=0.6, label="smoother - batch")
        ax.axvline(-3, color="k", lw=0.5)
        ax.axvline(3, color="k", lw=0.5)
        ax.set_title(f"{g}: difference / combined sigma", fontsize=8)
        ax.tick_params(labelsize=6)
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
            break
    fig.tight_layout()
    path = out / "fig_differences.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths


def write(r: dict, out_dir: str | Path) -> dict:
    """compare.json, report.md and the figures in out_dir; returns the result without its traces."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    any_run = next(iter(r["_traces"].values()))
    res = json_safe({k: v for k, v in r.items() if k != "_traces"})
    return write_report(out, res, "compare.json",
                        {"report.md": lambda d: markdown(d, d["outputs"]["figures"])},
                        lambda: [str(p) for p in figures(r, out, parameters(tuple(any_run.body.accel_names)))])
