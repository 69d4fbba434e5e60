"""A campaign's aggregates from its stored task results, in spec order (so every engine, and a
resumed run, gives the same numbers): NEES and NIS pass rates, error distributions per state
against their sigmas, detection and false-alarm rates per effect, time per task.

Timing is kept apart from the aggregate proper: it is the one thing that differs between runs.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from ..diagnosis.scoring import rates, rms_over_clean, trace_rates
from .spec import Campaign, Task

BOUNDS = (0.025, 0.975)  # two-sided 95 % chi-squared bounds


def _group(t: Task) -> str:
    """Tasks that differ only in seed (or recording) form one group."""
    if t.recording:
        return t.setting
    name = t.scenario if not t.scenario or "/" not in t.scenario else t.scenario.rsplit("/", 1)[-1]
    return " ".join(x for x in (name, t.case, t.setting if t.setting != "default" else "") if x)


def _inside(value: float, dof: int) -> bool:
    lo, hi = chi2.ppf(BOUNDS, dof)
    return bool(lo <= value <= hi)


def _replay_group(rs: list[dict]) -> dict:
    out: dict = {"tasks": len(rs)}
    with_truth = [r for r in rs if "nees" in r]
    if with_truth:
        n = [r["nees"] for r in with_truth]
        out["nees"] = {"dof": n[0]["dof"], "bounds": chi2.ppf(BOUNDS, n[0]["dof"]).tolist(),
                       "values": [x["nees"] for x in n],
                       "pass_rate": float(np.mean([_inside(x["nees"], x["dof"]) for x in n])),
                       "mean_over_dof": float(np.mean([x["nees"] / x["dof"] for x in n]))}
        obs = [x for x in n if x["observed_dof"] > 0]
        if obs:
            out["observed_nees"] = {
                "pass_rate": float(np.mean([_inside(x["observed_nees"], x["observed_dof"]) for x in obs])),
                "mean_over_dof": float(np.mean([x["observed_nees"] / x["observed_dof"] for x in obs]))}
        ext = [x for x in n if x["extra_dof"] > 0]
        if ext:
            out["extra_nees"] = {"dof": ext[0]["extra_dof"], "values": [x["extra_nees"] for x in ext],
                                 "pass_rate": float(np.mean([_inside(x["extra_nees"], x["extra_dof"]) for x in ext]))}
        out["errors"] = _error_distributions(with_truth)
    sensors = list(rs[0]["nis"])
    nis = np.array([[r["nis"][s] for s in sensors] for r in rs])
    acc = np.array([[r["accepted"][s] for s in sensors] for r in rs])
    # A sensor's mean NIS over N accepted scalar updates is chi2(N)/N if the filter is consistent.
    out["nis"] = {}
    for j, s in enumerate(sensors):
        used = acc[:, j] > 0  # a sensor with no accepted update (withheld all along) has no NIS
        out["nis"][s] = {"mean": float(nis[used, j].mean()) if used.any() else None,
                         "pass_rate": float(np.mean([_inside(v * a, a) for v, a in zip(nis[used, j], acc[used, j])]))
                         if used.any() else None, "tasks": int(used.sum())}
    return out


def _compare_group(rs: list[dict]) -> dict:
    """compare's EKF-against-batch consistency over the tasks, and the batch's z against the truth."""
    params = sorted({k for r in rs for k in r["by_parameter"]})
    out: dict = {"tasks": len(rs), "fraction_within_3sigma": [r["fraction_within_3sigma"] for r in rs],
                 "by_parameter": {k: [r["by_parameter"].get(k) for r in rs] for k in params}}
    for kind in ("inertia_ratios", "accel_scale"):
        z = [e["z"] for r in rs for e in r.get("batch_truth_z", []) if e["parameter"].startswith(kind)]
        if z:
            out[f"batch_{kind}_within_3sigma"] = {"fraction": float(np.mean(np.abs(z) <= 3.0)), "count": len(z),
                                                  "worst_abs_z": float(np.max(np.abs(z)))}
    return out


def _error_distributions(rs: list[dict]) -> dict:
    """Per state element: the normalised errors z = (estimate - truth) / sigma over the tasks."""
    out: dict = {}
    for state, v in rs[0]["truth_check"].items():
        names = v.get("names") or [f"{state}[{i}]" for i in range(len(v["z"]))]
        Z = np.array([r["truth_check"][state]["z"] for r in rs if state in r["truth_check"]], float)
        E = np.array([r["truth_check"][state]["error"] for r in rs if state in r["truth_check"]], float)
        for j, name in enumerate(names):
            z = Z[:, j]
            out[name] = {"z_mean": float(z.mean()), "z_std": float(z.std(ddof=1)) if len(z) > 1 else float("nan"),
                         "within_2_sigma": float(np.mean(np.abs(z) < 2.0)),
                         "within_3_sigma": float(np.mean(np.abs(z) < 3.0)), "rms_error": float(np.sqrt((E[:, j] ** 2).mean())),
                         "z": z.tolist()}
    return out


def _diagnose_groups(c: Campaign, results: dict[str, dict]) -> dict:
    """Per case: detection and false-alarm rates as the diagnosis grid reports them (diagnosis.scoring.rates), with the
    median detection limit per effect and sensor."""
    ok = [(t, results[t.key]) for t in c.tasks if "error" not in results[t.key] and "score" in results[t.key]]
    clean = {(t.scenario, t.setting, t.seed): r["before"] for t, r in ok if not t.effects and not t.recording}
    rows = []
    for t, r in ok:
        score = dict(r["score"])
        ref = None if t.recording else clean.get((t.scenario, t.setting, t.seed))
        if ref is not None:
            score.update(rms_over_clean(r["after"], ref))
        rows.append({"case": _group(t), "seconds": r["seconds"], "found": r["found"], "score": score})
    out = rates(rows) if rows else {}
    for case in out:
        lims = [r["detection_limit"] for t, r in ok if _group(t) == case and r.get("detection_limit")]
        # null: a coefficient the pass leaves undetermined (no limit at all)
        out[case]["detection_limit"] = {
            e: {s: float(np.median([d[e][s] if d[e][s] is not None else np.inf for d in lims if e in d and s in d[e]]))
                for s in lims[0][e]}
            for e in (lims[0] if lims else {})}
    return out


def aggregate(c: Campaign, results: dict[str, dict]) -> dict:
    """The campaign's aggregate (deterministic) and timing, from the results by task key."""
    failed = [{"key": t.key, "label": t.label, "error": results[t.key]["error"]}
              for t in c.tasks if "error" in results[t.key]]
    groups: dict[str, list[dict]] = {}
    for t in c.tasks:
        r = results[t.key]
        if "error" not in r:
            groups.setdefault(_group(t), []).append(r)
    if c.run == "replay":
        agg = {g: _replay_group(rs) for g, rs in groups.items()}
    elif c.run == "diagnose":
        agg = _diagnose_groups(c, results)
        for d in agg.values():
            d.pop("seconds_per_task", None)  # timing goes below, with the rest of it
    elif c.run == "compare":
        agg = {g: _compare_group(rs) for g, rs in groups.items()}
    elif c.run == "trace":
        rows = [{"case": _group(t), **results[t.key]} for t in c.tasks
                if "error" not in results[t.key] and "score" in results[t.key]]
        agg = trace_rates(rows) if rows else {}
    else:
        agg = {g: {"tasks": len(rs), "intervals": [r["intervals"] for r in rs]} for g, rs in groups.items()}
    secs = [results[t.key]["seconds"] for t in c.tasks]
    timing = {"seconds_per_task": {"mean": float(np.mean(secs)), "median": float(np.median(secs)),
                                   "max": float(np.max(secs))} if secs else {},
              "by_group": {g: float(np.mean([r["seconds"] for r in rs])) for g, rs in groups.items()}}
    return {"groups": agg, "failed": failed, "timing": timing}
