"""Recursive against batch: the paper's interval method and the estimators that follow the pass (the
EKF and its RTS smoother by default, any other estimator of the registry by name), interval by
interval, on the same recordings; differences in units of the combined sigma; errors against the
simulation truth where the recording carries it (scoring only). The results dictionary; the page
and figures are report/compare_report.py's.

Per batch interval and parameter: the batch estimate with its standard error
(interval_method/estimator.interval_values), each trace averaged over the interval with its mean
sigma (the estimates are strongly correlated in time, so averaging does not shrink the sigma),
and z = (estimate - batch) / sqrt(sigma^2 + sigma_batch^2). Both use the same data, so that
combined sigma is an upper bound on the sigma of the difference: |z| > 3 is a real disagreement.
The consistency tables are given for the first trace (the EKF's); every trace has its own z and
its fraction within 3 sigma.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import estimators as registry
from ..config.body import Body
from ..ekf.estimator import traces as ekf_traces
from ..ekf.output import OBSERVED_FRACTION
from ..interval_method.estimator import results_of
from ..model.inertia import principal_axes
from ..spec.estimator import Trace
from ..telemetry.mcap_io import Recording

Z_LIMIT = 3.0
DEFAULT_ESTIMATORS = ("ekf",)


@dataclass(frozen=True)
class Param:
    """One compared parameter: its name (the state table's), its unit and its group."""

    name: str
    unit: str
    group: str


def parameters(accel_names: tuple[str, ...]) -> list[Param]:
    """Every compared parameter, in report order."""
    out = [Param(f"rate_rad_s[{c}]", "rad/s", "rate") for c in "xyz"]
    out += [Param(f"cm_m[{c}]", "m", "c.m.") for c in "xyz"]
    out += [Param(f"accel_bias_m_s2.{n}", "m/s^2", "bias") for n in accel_names]
    out += [Param(f"accel_scale.{n}", "1", "scale") for n in accel_names]
    out += [Param("inertia_ratios.A_over_C", "1", "inertia"), Param("inertia_ratios.B_over_C", "1", "inertia")]
    out += [Param(f"torque_N_m[{c}]", "N m", "torque") for c in "xyz"]
    return out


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


def _note(p: Param, e: dict, row: dict, label: str, prior_sigma: float) -> str:
    """Why a pair disagrees, from what is known at that interval (or 'not explained')."""
    why = []
    who = "EKF" if label == "ekf" else label
    if "truth" in e:  # simulated data: which side is off (scoring only)
        zb = (e["batch"]["value"] - e["truth"]) / e["batch"]["sigma"] if e["batch"]["sigma"] > 0 else np.inf
        ze = (e[label]["value"] - e["truth"]) / e[label]["sigma"] if e[label]["sigma"] > 0 else np.inf
        if abs(zb) > Z_LIMIT:
            why.append(f"the batch estimate is {zb:+.1f} of its sigma off the truth (the {who} {ze:+.1f})")
        elif abs(ze) > Z_LIMIT:
            why.append(f"the {who} estimate is {ze:+.1f} of its sigma off the truth (the batch {zb:+.1f})")
    if prior_sigma > 0 and e[label]["sigma"] > OBSERVED_FRACTION * prior_sigma:
        why.append(f"the {who} has not yet observed it (sigma above half its prior)")
    if p.group == "c.m." and row["rate_magnitude_rad_s"] < 0.06:
        why.append(f"slow spin ({row['rate_magnitude_rad_s']:.3f} rad/s): the c.m. is weakly seen (1 mm = "
                   f"{row['rate_magnitude_rad_s'] ** 2 * 1e-3:.1e} m/s^2)")
    if p.group == "torque" and row.get("hpt_bar", 0.0) > 1.0:
        why.append("the leak torque varies with HPT within the group")
    if p.group in ("bias", "scale") and row["start_s"] - e.get("run_start_s", 0.0) < 1800:
        why.append(f"early in the pass: the {who}'s estimate is still converging while the batch one uses the whole pass")
    return "; ".join(why) if why else "not explained"


def _traces_of(name: str, path: str, body: Body | None, model, runs: dict, say) -> dict[str, Trace]:
    """label -> Trace of one estimator over one recording (the EKF: filtered and smoothed)."""
    if name == "ekf" and path in runs:
        return ekf_traces(runs[path])
    say(f"{name} over {path}")
    options = {"smooth": True} if name == "ekf" else {}
    return registry.run(name, [path], body, model, **options).traces


def compare(paths: list[str | Path], body: Body | None = None, model: str | Path | None = None,
            progress: Callable[[str], None] | None = None, batch_result: dict | None = None,
            runs: dict | None = None, estimators: tuple[str, ...] = DEFAULT_ESTIMATORS) -> dict:
    """The estimators' traces and the batch on the same recordings, interval by interval: the results dictionary.

    estimators: the registry's estimators whose traces are set against the batch, the first one's
    first trace giving the consistency tables (default: the EKF, with its smoother). batch_result
    (the batch's JSON-safe results) and runs (recording -> smoothed EkfRun) are taken as given when
    a caller has them already for these recordings and this model (the demo)."""
    say = progress or (lambda _s: None)
    paths = [str(Path(p)) for p in paths]  # one spelling: the batch's sources, the traces' keys, runs' keys
    estimators = tuple(estimators)
    for name in estimators:
        spec = registry.get(name)
        if not spec.causal:
            raise ValueError(f"compare: {name!r} is not an estimator that follows the pass (the batch is the reference)")
    if batch_result is None:
        say("batch: the paper's interval method")
    b = results_of(batch_result) if batch_result is not None else registry.run("batch", paths, body)
    runs = {str(Path(k)): v for k, v in (runs or {}).items()}
    traces: dict[str, dict[str, Trace]] = {p: {} for p in paths}
    for name in estimators:
        for p in paths:
            traces[p].update(_traces_of(name, p, body, model, runs, say))
    labels = list(dict.fromkeys(k for by in traces.values() for k in by))
    body_of = body if body is not None else Recording(paths[0]).body()
    params = parameters(tuple(body_of.accel_names))
    first_labels = [k for k in labels if k in next(iter(traces.values())) and k in _labels_of(estimators[0])]
    rows_out, pairs = [], []
    within_by = {k: [] for k in labels[1:]}
    nees: dict[str, list] = {"batch": [], **{k: [] for k in labels}}
    for iv in b.intervals:
        row = iv.row
        tr = traces[iv.source]
        rec = Recording(iv.source)
        bv = iv.values
        truth = _truth(rec, body_of, iv.start_s, iv.end_s) if rec.has_truth else {}
        entry = {"index": iv.index, "source": iv.source, "start_s": iv.start_s, "end_s": iv.end_s,
                 "spin_rad_s": row["rate_magnitude_rad_s"], "params": {}}
        e2: dict[str, list] = {"batch": [], **{k: [] for k in labels}}
        for p in params:
            if p.name not in bv:
                continue
            means = {k: tr[k].mean_over(p.name, iv.start_s, iv.end_s) for k in labels if k in tr}
            if any(means.get(k) is None for k in first_labels):
                continue
            means = {k: m for k, m in means.items() if m is not None}
            bval, bsig = bv[p.name]
            e: dict = {"batch": {"value": bval, "sigma": bsig}}
            e.update({k: {"value": m[0], "sigma": m[1]} for k, m in means.items()})
            e.update({f"z_{k}_batch": (m[0] - bval) / np.hypot(m[1], bsig) for k, m in means.items()})
            first = tr[labels[0]]
            e["run_start_s"] = float(first.t_s[0])
            if p.name in truth:
                tv = truth[p.name]
                e["truth"] = tv
                e["error"] = {"batch": bval - tv, **{k: m[0] - tv for k, m in means.items()}}
                for k, (v, sg) in (("batch", (bval, bsig)), *means.items()):
                    if sg > 0:
                        e2[k].append(((v - tv) / sg) ** 2)
            if abs(e[f"z_{labels[0]}_batch"]) > Z_LIMIT:
                j = first.index(p.name)
                prior = float(first.prior_sigma[j]) if first.prior_sigma is not None else 0.0
                e["note"] = _note(p, e, row, labels[0], prior)
            del e["run_start_s"]
            entry["params"][p.name] = e
            pairs.append((p, e, entry))
            for k in within_by:
                if f"z_{k}_batch" in e:
                    within_by[k].append(abs(e[f"z_{k}_batch"]) <= Z_LIMIT)
        for k in nees:
            if e2[k]:
                nees[k].append((float(np.sum(e2[k])), len(e2[k])))
        rows_out.append(entry)
    z1 = f"z_{labels[0]}_batch"
    within = [abs(e[z1]) <= Z_LIMIT for _p, e, _r in pairs]
    by_group: dict[str, dict] = {}
    for p, e, _r in pairs:
        g = by_group.setdefault(p.group, {"pairs": 0, "within_3sigma": 0, "max_abs_z": 0.0, "z": []})
        g["pairs"] += 1
        g["within_3sigma"] += int(abs(e[z1]) <= Z_LIMIT)
        g["max_abs_z"] = max(g["max_abs_z"], abs(e[z1]))
        g["z"].append(e[z1])
    for g in by_group.values():
        g["fraction_within_3sigma"] = g["within_3sigma"] / max(g["pairs"], 1)
        g["median_abs_z"] = float(np.median(np.abs(g.pop("z"))))
    worst = sorted(pairs, key=lambda q: -abs(q[1][z1]))
    consistency = {"pairs": len(pairs), "within_3sigma": int(sum(within)),
                   "fraction_within_3sigma": float(np.mean(within)) if within else None}
    consistency.update({f"{k}_fraction_within_3sigma": float(np.mean(v)) if v else None for k, v in within_by.items()})
    consistency.update({
        "by_parameter": by_group,
        "larger": [{"interval": r["index"], "start_s": r["start_s"], "parameter": p.name, "z": e[z1],
                    "note": e.get("note", "")} for p, e, r in worst if abs(e[z1]) > Z_LIMIT]})
    out = {
        "sources": paths,
        "estimates": labels,
        "intervals": rows_out,
        "consistency": consistency,
        "batch_summary": {"intervals": b.summary["counts"]["intervals"], "iterated": b.summary["counts"]["iterated"]},
    }
    if any(nees.values()):
        out["nees"] = {k: {"mean_per_interval": float(np.mean([v for v, _ in x])) if x else None,
                           "dof_per_interval": float(np.mean([d for _, d in x])) if x else None,
                           "kind": "diagonal (the estimators' cross-correlations are not all known)"}
                       for k, x in nees.items()}
        errs = {}
        for p in params:
            vals = [r["params"][p.name]["error"] for r in rows_out if p.name in r["params"] and "error" in r["params"][p.name]]
            if vals:
                errs[p.name] = {k: float(np.sqrt(np.mean([v[k] ** 2 for v in vals if k in v])))
                                for k in ("batch", *labels) if any(k in v for v in vals)}
        out["rms_error_against_truth"] = errs
    out["_traces"] = traces
    out["_parameters"] = [{"name": p.name, "unit": p.unit, "group": p.group} for p in params]
    return out


def _labels_of(name: str) -> tuple[str, ...]:
    """The trace labels an estimator gives (the registry's declaration; its name where it declares none)."""
    return registry.get(name).traces or (name,)
