"""A campaign's report: report.md with its tables, and PNG figures (NEES per task against its
bounds, normalised errors per state, detection rates per case)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from .plotting import plt


def _md_replay(name: str, g: dict) -> list[str]:
    lines = [f"### {name} ({g['tasks']} tasks)", ""]
    if "nees" in g:
        n = g["nees"]
        lines.append(f"NEES of {n['dof']} states inside its 95 % bounds [{n['bounds'][0]:.1f}, {n['bounds'][1]:.1f}] "
                     f"on {n['pass_rate'] * 100:.0f} % of tasks; mean NEES/dof {n['mean_over_dof']:.2f}.")
        if "observed_nees" in g:
            o = g["observed_nees"]
            lines.append(f"Over the states the filter reports as observed: inside on {o['pass_rate'] * 100:.0f} %, "
                         f"mean NEES/dof {o['mean_over_dof']:.2f}.")
        lines.append("")
    lines += ["| sensor | mean NIS | inside 95 % bounds |", "|---|---:|---:|"]
    lines += [f"| {s} | {v['mean']:.3f} | {v['pass_rate'] * 100:.0f} % |" if v["mean"] is not None
              else f"| {s} | - | no accepted updates |" for s, v in g["nis"].items()]
    if "errors" in g:
        lines += ["", "| state | mean z | std z | within 2 sigma | rms error |", "|---|---:|---:|---:|---:|"]
        lines += [f"| {k} | {v['z_mean']:+.2f} | {v['z_std']:.2f} | {v['within_2_sigma'] * 100:.0f} % | {v['rms_error']:.3g} |"
                  for k, v in g["errors"].items()]
    return lines + [""]


def _md_diagnose(groups: dict) -> list[str]:
    lines = ["| case | seeds | anything added | other effects added | found (right sensor) | within 3 sigma | "
             "worst rms after / clean (EKF, batch, torque) |", "|---|---:|---:|---:|---|---|---|"]
    for case, d in groups.items():
        found = ", ".join(f"{k.split('.', 1)[1]} {v * 100:.0f} %" for k, v in d.items() if k.startswith("found."))
        within = ", ".join(f"{v * 100:.0f} %" for k, v in d.items() if k.startswith("within_3_sigma."))
        ratio = ", ".join(f"{d[k]:.3f}" for k in ("worst_rms_after_over_clean", "worst_batch_rms_after_over_clean",
                                                  "worst_torque_rms_after_over_clean") if k in d)
        lines.append(f"| {case} | {d['seeds']} | {d['anything_added']} | {d['false_additions']} | {found or '-'} | "
                     f"{within or '-'} | {ratio or '-'} |")
    return lines + [""]


def _figures(summary: dict, folder: Path) -> list[str]:
    out = []
    groups = summary["aggregate"]["groups"]
    if summary["run"] == "replay" and any("nees" in g for g in groups.values()):
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for name, g in groups.items():
            if "nees" in g:
                v = g["nees"]["values"]
                ax.plot(np.arange(1, len(v) + 1), v, "o", label=name)
                ax.axhspan(*g["nees"]["bounds"], color="0.9", zorder=0)
        ax.set_xlabel("task")
        ax.set_ylabel("NEES")
        ax.set_title("NEES per task; grey: the 95 % bounds")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(folder / "nees.png", dpi=110)
        plt.close(fig)
        out.append("nees.png")
        for name, g in groups.items():
            if "errors" not in g:
                continue
            keys = list(g["errors"])
            fig, ax = plt.subplots(figsize=(max(6, 0.25 * len(keys)), 3.5))
            ax.boxplot([g["errors"][k]["z"] for k in keys])
            ax.set_xticks(range(1, len(keys) + 1), keys, rotation=90, fontsize=6)
            for y in (-2, 2):
                ax.axhline(y, color="r", lw=0.6)
            ax.set_ylabel("(estimate - truth) / sigma")
            ax.set_title(f"{name}: normalised final errors over the tasks")
            fig.tight_layout()
            fname = f"errors_{''.join(c if c.isalnum() else '_' for c in name)}.png"
            fig.savefig(folder / fname, dpi=110)
            plt.close(fig)
            out.append(fname)
    if summary["run"] == "diagnose" and groups:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        names = list(groups)
        det = [np.mean([v for k, v in groups[c].items() if k.startswith("found.")] or [np.nan]) for c in names]
        fa = [groups[c]["anything_added"] / groups[c]["seeds"] if not any(k.startswith("found.") for k in groups[c])
              else np.nan for c in names]
        x = np.arange(len(names))
        ax.bar(x - 0.2, det, 0.4, label="detection rate")
        ax.bar(x + 0.2, fa, 0.4, label="false-alarm rate (clean)")
        ax.axhline(0.9, color="g", lw=0.6)
        ax.axhline(0.05, color="r", lw=0.6)
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=7)
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(folder / "detection.png", dpi=110)
        plt.close(fig)
        out.append("detection.png")
    return out


def _md_compare(name: str, g: dict) -> list[str]:
    """compare's consistency per parameter group, and the batch against the truth."""
    f = g["fraction_within_3sigma"]
    out = [f"## {name}", "", f"{g['tasks']} tasks. compare's fraction of EKF-batch pairs within 3 combined sigma: "
           f"mean {sum(f) / len(f):.3f}, lowest {min(f):.3f}.", "", "| parameter | mean | lowest |", "|---|---|---|"]
    for p, v in g["by_parameter"].items():
        v = [x for x in v if x is not None]
        if v:
            out.append(f"| {p} | {sum(v) / len(v):.3f} | {min(v):.3f} |")
    for kind in ("inertia_ratios", "accel_scale"):
        b = g.get(f"batch_{kind}_within_3sigma")
        if b:
            out += ["", f"Batch {kind} against the truth: |z| <= 3 on {100 * b['fraction']:.1f} % of {b['count']} "
                        f"(worst |z| {b['worst_abs_z']:.1f})."]
    return out + [""]


def _md_trace(groups: dict) -> list[str]:
    """The tracer grid: per case, right channel, right mechanism, added, a wrong term on the channel; added
    elsewhere, unexplained, time."""
    L = ["| case | seeds | right channel | right mechanism | added | wrong term there | added elsewhere | unexplained "
         "| tracer s |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, g in groups.items():
        def rate(key: str) -> str:
            v = [x for k, x in g.items() if k.startswith(key + ".")]
            return f"{100 * v[0]:.0f} %" if v else "-"
        L.append(f"| {name} | {g['seeds']} | {rate('right_channel')} | {rate('right_mechanism')} | {rate('added')} | "
                 f"{rate('wrong_term_added')} | {100 * g['added_elsewhere']:.0f} % | {100 * g['unexplained']:.0f} % | {g['tracer_seconds']:.1f} |")
    return L + [""]


def write(summary: dict, folder: str | Path) -> dict:
    """report.md and the figures in folder; returns {report, figures}."""
    folder = Path(folder)
    agg = summary["aggregate"]
    t = summary["tasks"]
    lines = [f"# Campaign {summary['campaign']}", "",
             f"Spec `{summary['spec']}`, run `{summary['run']}`, engine `{summary['engine']}` with "
             f"{summary['workers']} worker(s). {t['total']} tasks: {t['computed']} computed now, {t['reused']} "
             f"reused from earlier runs, {len(agg['failed'])} failed.", ""]
    if summary["run"] == "replay":
        for name, g in agg["groups"].items():
            lines += _md_replay(name, g)
    elif summary["run"] == "diagnose":
        lines += _md_diagnose(agg["groups"])
    elif summary["run"] == "compare":
        for name, g in agg["groups"].items():
            lines += _md_compare(name, g)
    elif summary["run"] == "trace":
        lines += _md_trace(agg["groups"])
    else:
        lines += [f"- {name}: {g['tasks']} tasks, intervals {g['intervals']}" for name, g in agg["groups"].items()] + [""]
    if agg["failed"]:
        lines += ["## Failed tasks", ""] + [f"- {f['label']} (`{f['key']}`): {f['error']}" for f in agg["failed"]] + [""]
    tm = agg["timing"]
    if tm.get("seconds_per_task"):
        s = tm["seconds_per_task"]
        lines += ["## Time", "", f"{s['mean']:.1f} s per task (median {s['median']:.1f}, max {s['max']:.1f}); "
                  f"this run: {summary['wall_s']:.0f} s wall"
                  + (f", {summary['tasks_per_min']:.1f} tasks/min" if summary.get("tasks_per_min") else "") + ".", ""]
    figures = _figures(summary, folder)
    lines += [f"![{f}]({f})" for f in figures]
    report = folder / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return {"report": str(report), "figures": [str(folder / f) for f in figures]}
