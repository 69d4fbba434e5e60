"""The diagnosis' conclusions from its paths' evidence, as JSON: what counts as found, what stays unexplained.

The registry stage: a batch finding counts only where the EKF, a different estimator on the same
data, confirms it (the batch model's own misfit replicates on even and odd intervals); a torque
law's registry finding stands on its held-out intervals (both estimators free the torque, so
there is no second opinion); a lead (no registry effect has the regressor) is an indication. The
signals stage: the tracer's findings, in the diagnosis' `found` form once added, and what stays
significant with the final model, with its signature.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
from scipy import stats

from ... import effects as fx
from ...interval_method.spin_torque import law_summary
from .paths import torque_law
from .tracer import MISFIT_P, TraceResult


def finding_json(f, path: str) -> dict:
    """A path's finding (a dataclass) as JSON: its coefficients on the named sensors, every sensor's under all_sensors."""
    d = asdict(f)
    d["path"] = path
    d["all_sensors"] = d["coefficient"]
    d["coefficient"] = {s: d["all_sensors"][s] for s in f.sensors}
    d["sensor"] = ",".join(f.sensors)
    return d


def batch_findings(r) -> dict[str, dict]:
    """The batch intervals' findings (batch_intervals.LoopResult) by effect (a lead: unregistered:<name>)."""
    batch = {}
    for f in r.found:
        d = finding_json(f, "batch")
        d["effect"] = f.effect or f"unregistered:{f.candidate}"
        d["evidence"] = (f"batch intervals: F = {f.F:.1f}, p = {f.p_value:.1e} < {f.threshold_p:.1e} (alpha / "
                         f"candidates); residual sum of squares down {f.rss_drop_fraction * 100:.1f} %; replicated on "
                         f"even and odd intervals (t {', '.join(f'{k} {v:+.1f}' for k, v in f.halves_t.items())})")
        batch[d["effect"]] = d
    return batch


def ekf_finding(f, window: str = "pass") -> dict:
    """The EKF's-state finding (ekf_state.EkfFinding) in the `found` form, with its evidence."""
    d = finding_json(f, "ekf")
    d["evidence"] = (f"EKF with the effect in its state: chi2 = {f.chi2:.1f} on {f.dof} dof, p = {f.p_value:.1e} "
                     f"< {f.threshold_p:.1e} (alpha / candidates); replicated on each half of the {window} alone "
                     f"(z {', '.join(f'{k} {v:+.1f}' for k, v in f.halves_z.items())})")
    return d


def confirmed(batch: dict[str, dict], er) -> tuple[list[dict], list[dict], list[dict]]:
    """(found, unconfirmed, indications) from the batch's findings and the EKF's (ekf_state.EkfLoopResult):
    an effect found on both takes the batch's coefficients and sensors (the careful analysis: on
    simulated passes the closer to the truth), the EKF's alongside."""
    found = []
    for f in er.found:
        d = ekf_finding(f)
        if f.effect in batch and set(batch[f.effect]["sensors"]) & set(f.sensors):
            b = dict(batch[f.effect])
            b["path"] = "batch+ekf"
            b["evidence"] = b["evidence"] + "; confirmed by the " + d["evidence"]
            b["ekf_coefficient"] = d["all_sensors"]
            b["ekf_sensors"] = d["sensors"]
            d = b
        found.append(d)
    both = {d["effect"] for d in found if d["path"] == "batch+ekf"}
    unconfirmed = [{"effect": e, "sensor": d["sensor"], "evidence": d["evidence"],
                    "why": "a registry effect the EKF carries, not significant there on these sensors"}
                   for e, d in batch.items() if not e.startswith("unregistered:") and e not in both]
    indications = [{"effect": e, "sensor": d["sensor"], "regressor": d["regressor"], "coefficient": d["coefficient"],
                    "evidence": d["evidence"],
                    "why": "no registry effect has this regressor: nothing the estimators can add; "
                           "a lead for a new effect, or the batch model's own misfit"}
                   for e, d in batch.items() if e.startswith("unregistered:")]
    return found, unconfirmed, indications


def torque_findings(tr: torque_law.TorqueResult) -> tuple[list[dict], list[dict]]:
    """(found, indications) of the torque law's registry pass: its registry effects (a traced term is
    the signals stage's), and its leads."""
    found = [dict(f, path="batch-torque") for f in tr.found
             if not f["effect"].startswith("unregistered:") and not fx.traced.is_traced(f["effect"])]
    leads = [{"effect": f["effect"], "sensor": f["sensor"], "regressor": f["regressor"], "coefficient": f["coefficient"],
              "evidence": f["evidence"], "why": "no registry torque effect has this regressor: a lead for a new effect"}
             for f in tr.found if f["effect"].startswith("unregistered:")]
    return found, leads


def traced_torque_findings(tr: torque_law.TorqueResult) -> list[dict]:
    """The torque law's traced findings in the tracer's finding form (channel torque, its signal, its reading)."""
    out = []
    for f in tr.found:
        if not fx.traced.is_traced(f["effect"]):
            continue
        s = fx.traced.parse(f["effect"])[1]
        c = f["coefficient"]["torque"]
        out.append({"channel": "torque", "target": "torque", "signal": f["effect"][len(fx.traced.name("torque", "")):],
                    "term": f["effect"], "coefficient": c["value"], "sigma": c["sigma"], "unit": fx.get(f["effect"]).unit,
                    "meaning": s.meaning, "family": s.family, "operator": s.operator, "lag_s": s.lag_s,
                    "p": f["p_value"], "threshold_p": f["threshold_p"], "halves_z": f["halves_t"],
                    "path": "batch-torque", "z": c["t"],
                    "reading": f"the torque about the spin axis follows {s.meaning}"})
    return out


def truth_scores(found: list[dict], truth: dict) -> None:
    """Each finding of a simulated pass against the effect it names, where the simulation injected it (scoring only)."""
    for d in found:
        t = truth.get(d["effect"])
        if t is None:
            continue
        d["truth"] = {"sensor": t.get("sensor"), "value": t["value"]}
        for s, c in d["coefficient"].items():
            if t.get("sensor") in (None, "all", s):
                c["z_truth"] = (c["value"] - t["value"]) / c["sigma"]


def tracer_finding(f: dict) -> dict:
    """A tracer finding in the diagnosis' `found` form (effect, sensors, coefficient table, evidence)."""
    z = f["z"]
    sigma = abs(f["coefficient"] / z) if z else float("nan")
    halves = ", ".join(f"{k} {v:+.1f}" for k, v in (f.get("halves_z") or {}).items())
    return {**f, "effect": f["term"], "sensor": f["channel"], "sensors": [f["channel"]],
            "regressor": f"{f['signal']}: {f['meaning']}",
            "coefficient": {f["channel"]: {"value": f["coefficient"], "sigma": sigma, "t": z}},
            "path": f"tracer:{f['path']}",
            "evidence": (f"{f['reading']} ({f['path']}): z = {z:+.1f} (calibrated by circular shifts), "
                         f"p = {f['p']:.1e} < {f['threshold_p']:.1e} (alpha / candidates x channels); "
                         f"replicated on each half (z {halves})")}


def torque_unexplained(tr: torque_law.TorqueResult) -> dict | None:
    """The spin-axis torque's misfit after the torque loop, with its signature, if p < tracer.MISFIT_P."""
    law = tr.after
    s = law_summary(law)
    dof = max(int(law.dof), 1)
    p = float(stats.chi2.sf(s["chi2_per_dof"] * dof, dof))
    if p >= MISFIT_P:
        return None
    r = np.asarray(law.residual_N_m, float)
    i = int(np.argmax(np.abs(r)))
    quarters = [float(np.sum(q ** 2)) for q in np.array_split(r, 4)]
    return {"channel": "torque", "target": "torque",
            "misfit": {"chi2_per_dof": s["chi2_per_dof"], "dof": dof, "p": p},
            "signature": {"largest_interval": i, "largest_residual_N_m": float(r[i]), "intervals": len(r),
                          "quarters_share": (np.array(quarters) / max(sum(quarters), 1e-300)).round(3).tolist(),
                          "lag1_autocorrelation": float(np.corrcoef(r[:-1], r[1:])[0, 1]) if len(r) > 2 else None}}


def batch_unexplained(ti: TraceResult, used: list[dict]) -> list[dict]:
    """The sensors whose interval residuals stay serially correlated (interval_signals.interval_misfit) with what was
    added: after the interval findings where all of them were added, else before them."""
    added = {a["term"] for a in used if "term" in a}
    out = []
    M = sum(c.target == "accel" for c in ti.channels)
    for c in ti.channels:
        if c.target != "accel" or not c.misfit_after:
            continue
        m = c.misfit_after if all(f["term"] in added for f in c.found) else c.misfit_before
        if m["p"] < MISFIT_P / M:
            out.append({"channel": c.channel, "target": "accel", "path": "batch-intervals", "misfit": m,
                        "signature": {k: v for k, v in m.items() if k != "p"}})
            if any("block" in a and a["channel"] == c.channel for a in used):
                out[-1]["why"] = (f"the interval fit holds each bias constant: the random walk on {c.channel} "
                                  "that the EKF now carries is not a term the batch path can take")
    return out
