"""The recursive-against-batch page: compare.json, report.md and the figures, rendered from compare's results.

Every estimate compared (results["estimates"], the labels of the traces: "ekf", "smoother", and
one per further estimator) is drawn with its 1-sigma band over the batch's interval points; the
first is the one the consistency tables are given for. The traces themselves travel beside the
JSON (results["_traces"]: source -> label -> spec.estimator.Trace; results["_parameters"]: the
compared parameters with their groups) and are not written to it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..outputs import write_report
from ..serialise import json_safe
from .plotting import plt

GROUPS = ("rate", "c.m.", "bias", "scale", "inertia", "torque")


def _fmt(v: float, unit: str) -> str:
    return f"{v:.4f}" if unit == "1" and abs(v) > 0.1 else f"{v:.3e}"


def _title(label: str) -> str:
    return "EKF" if label == "ekf" else label


def markdown(r: dict, figures: list[str]) -> str:
    """The report page."""
    c = r["consistency"]
    labels = r["estimates"]
    first, others = labels[0], labels[1:]
    L = [f"# Recursive against batch: {', '.join(Path(s).name for s in r['sources'])}", "",
         f"{r['batch_summary']['intervals']} batch intervals; {c['pairs']} interval/parameter pairs. "
         f"{_title(first)} against batch: **{c['within_3sigma']} of {c['pairs']} "
         f"({c['fraction_within_3sigma'] * 100:.1f} %) within 3 combined sigma**"
         + "".join(f"; {_title(k)} against batch: {c[f'{k}_fraction_within_3sigma'] * 100:.1f} %" for k in others
                   if c.get(f"{k}_fraction_within_3sigma") is not None) + ".", "",
         f"Combined sigma = sqrt(sigma_{_title(first)}^2 + sigma_batch^2): both estimators use the same data, so "
         "this bounds the sigma of their difference from above.", "",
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
        L += ["", "NEES is diagonal (per-parameter z^2 summed), since the estimators' cross-correlations are "
                  "not all known.", "", "| parameter | rms error batch | " + " | ".join(map(_title, labels)) + " |",
              "|---|---:|" + "---:|" * len(labels)]
        for n, v in r["rms_error_against_truth"].items():
            L.append(f"| {n} | {v['batch']:.3e} | " + " | ".join(
                f"{v[k]:.3e}" if k in v else "-" for k in labels) + " |")
    L += ["", "## Interval by interval (rate, c.m., inertia ratios)", "",
          "| interval | start s | spin rad/s | parameter | batch | " + " | ".join(map(_title, labels)) + " | "
          + " | ".join(f"z {_title(k)}" for k in labels) + " |",
          "|---:|---:|---:|---|---:|" + "---:|" * (2 * len(labels))]
    for row in r["intervals"]:
        for n, e in row["params"].items():
            if not (n.startswith("rate") or n.startswith("cm") or n.startswith("inertia")):
                continue
            u = "1" if n.startswith("inertia") else "x"
            L.append(f"| {row['index']} | {row['start_s']:.0f} | {row['spin_rad_s']:.3f} | {n} | "
                     f"{_fmt(e['batch']['value'], u)} +- {e['batch']['sigma']:.1e} | "
                     + " | ".join(f"{_fmt(e[k]['value'], u)} +- {e[k]['sigma']:.1e}" if k in e else "-" for k in labels)
                     + " | " + " | ".join(f"{e[f'z_{k}_batch']:+.2f}" if k in e else "-" for k in labels) + " |")
    L += ["", "Bias, scale and torque for every interval are in compare.json.", "", "## Figures", ""]
    L += [f"![{Path(f).stem}]({Path(f).name})" for f in figures]
    return "\n".join(L) + "\n"


def figures(r: dict, out: Path) -> list[Path]:
    """Time series (every trace with its 1-sigma band, the batch's interval points) and z histograms."""
    params = r["_parameters"]
    traces = r["_traces"]
    labels = r["estimates"]
    paths = []
    groups = [("fig_rate_cm", [p for p in params if p["group"] in ("rate", "c.m.")], 3),
              ("fig_bias_scale", [p for p in params if p["group"] in ("bias", "scale")], 6),
              ("fig_inertia_torque", [p for p in params if p["group"] in ("inertia", "torque")], 3)]
    for name, ps, ncol in groups:
        nrow = int(np.ceil(len(ps) / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.6 * nrow), squeeze=False)
        for ax, p in zip(axes.flat, ps):
            for by_label in traces.values():
                for c, label in enumerate(labels):
                    tr = by_label.get(label)
                    j = tr.index(p["name"]) if tr is not None else -1
                    if j < 0:
                        continue
                    t, X, S = tr.t_s, tr.value, tr.sigma
                    k = max(1, len(t) // 4000)
                    ax.plot(t[::k] / 3600, X[::k, j], lw=0.6, color=f"C{c}", label=_title(label))
                    ax.fill_between(t[::k] / 3600, X[::k, j] - S[::k, j], X[::k, j] + S[::k, j], color=f"C{c}",
                                    alpha=0.2)
            pts = [(0.5 * (row["start_s"] + row["end_s"]), row["params"][p["name"]]["batch"]) for row in r["intervals"]
                   if p["name"] in row["params"]]
            if pts:
                tt = np.array([q[0] for q in pts]) / 3600
                ax.errorbar(tt, [q[1]["value"] for q in pts], yerr=[q[1]["sigma"] for q in pts], fmt="o", ms=2.5,
                            color="k", lw=0.7, label="batch")
                vals = np.array([q[1]["value"] for q in pts])
                span = np.ptp(vals) + 4 * np.median([q[1]["sigma"] for q in pts]) + 1e-12
                ax.set_ylim(vals.min() - span, vals.max() + span)
            ax.set_title(p["name"], fontsize=8)
            ax.set_xlabel("t (h)", fontsize=7)
            ax.tick_params(labelsize=6)
        for ax in list(axes.flat)[len(ps):]:
            ax.axis("off")
        labelled = [ax for ax in axes.flat if ax.get_legend_handles_labels()[0]]
        if labelled:
            labelled[0].legend(fontsize=6)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    fig, axes = plt.subplots(1, len(GROUPS), figsize=(18, 2.8))
    for ax, g in zip(axes, GROUPS):
        names = [p["name"] for p in params if p["group"] == g]
        bins = np.linspace(-6, 6, 25)
        for label in labels:
            z = [row["params"][n][f"z_{label}_batch"] for row in r["intervals"] for n in names
                 if n in row["params"] and f"z_{label}_batch" in row["params"][n]]
            if z:
                ax.hist(np.clip(z, -6, 6), bins=bins, alpha=0.6, label=f"{_title(label)} - batch")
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
    """compare.json, report.md and the figures in out_dir; returns the result without its traces (the "_" keys)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = json_safe({k: v for k, v in r.items() if not k.startswith("_")})
    return write_report(out, res, "compare.json",
                        {"report.md": lambda d: markdown(d, d["outputs"]["figures"])},
                        lambda: [str(p) for p in figures(r, out)])
