"""A diagnosis scored against the simulation truth: found with the right sensor, coefficient within
3 sigma, other effects added, residual rms after against the clean model on clean data; and the
rates over a grid of seeds. Campaigns run the grid (run = "diagnose": benchmarks/campaign_diagnose.toml
and the CI grid test); the estimators never see the truth, only score() reads it.
"""

from __future__ import annotations

import numpy as np

from ... import effects as fx

def score(r: dict, effects: tuple[str, ...], clean: dict | None = None) -> dict:
    """Per injected effect: found with its sensor, coefficient within 3 sigma; other effects added;
    with `clean` (the same seed's clean diagnosis' "before"), the worst ratio per sensor of the
    residual rms after to the clean model's on clean data (EKF innovations and batch intervals)."""
    specs = [fx.parse_spec(s) for s in effects]
    out = {"found": {}, "within_3_sigma": {}, "false_additions": 0}
    names = {s.name for s in specs}
    for s in specs:
        sensor = s.sensor or fx.get(s.name).default_sensor
        match = [f for f in r["found"] if f["effect"] == s.name]
        ok = bool(match) and (sensor in (None, "all") or sensor in match[0]["sensors"])
        out["found"][s.name] = ok
        zs = [c["z_truth"] for c in match[0]["coefficient"].values() if "z_truth" in c] if ok else []
        out["within_3_sigma"][s.name] = bool(zs) and all(abs(z) < 3.0 for z in zs)
    out["false_additions"] = len([f for f in r["found"] if f["effect"] not in names])
    if clean is not None:
        out.update(rms_over_clean(r.get("after", {}), clean))
    return out


def rms_over_clean(after: dict, clean: dict) -> dict:
    """The worst ratio per sensor of the residual rms after the diagnosis to the clean model's on
    clean data (`clean`: the same seed's clean diagnosis' "before"): EKF innovations and batch intervals."""
    out = {}
    for key, label in (("innovation_rms_m_s2", "rms_after_over_clean"),
                       ("residual_rms_m_s2", "batch_rms_after_over_clean"),
                       ("torque_residual_rms_N_m", "torque_rms_after_over_clean")):
        a = after.get(key)
        if a is not None and key in clean:
            out[label] = (a / clean[key] if np.isscalar(a) else max(a[k] / clean[key][k] for k in a))
    return out


def rates(results: list[dict]) -> dict:
    """Per case: detection rate per effect, within-3-sigma rate, false additions, worst rms ratio, time."""
    out: dict = {}
    for case in dict.fromkeys(r["case"] for r in results):
        rs = [r for r in results if r["case"] == case]
        d = {"seeds": len(rs), "seconds_per_task": float(np.mean([r["seconds"] for r in rs])),
             "anything_added": sum(bool(r["found"]) for r in rs),
             "false_additions": sum(r["score"]["false_additions"] for r in rs)}
        for name in rs[0]["score"]["found"]:
            d[f"found.{name}"] = sum(r["score"]["found"][name] for r in rs) / len(rs)
            d[f"within_3_sigma.{name}"] = sum(r["score"]["within_3_sigma"][name] for r in rs) / len(rs)
        for key in ("rms_after_over_clean", "batch_rms_after_over_clean", "torque_rms_after_over_clean"):
            ratios = [r["score"][key] for r in rs if key in r["score"]]
            if ratios:
                d[f"worst_{key}"] = float(max(ratios))
        out[case] = d
    return out


def score_trace(r: dict, effects: tuple[str, ...], expected: dict) -> dict:
    """Per injected effect: located (a finding or an unexplained misfit on its channel), right
    mechanism (a finding on its channel of an expected family and operator, or for a random walk a
    proposal there), added to the model file, a wrong term added on its channel; and what was
    added on other channels."""
    out: dict = {"right_channel": {}, "right_mechanism": {}, "added": {}, "wrong_term_added": {}}
    channels = set()
    for text in effects:
        name = text.split("=")[0].split(":")[0]
        exp = expected.get(name, {})
        sensor = text.split("=")[0].partition(":")[2] or exp.get("channel")
        channels.add(sensor)
        hits = [f for f in r["found"] if f["channel"] == sensor]
        located = bool(hits) or any(u["channel"] == sensor for u in r["unexplained"]) or any(
            p["channel"] == sensor for p in r["proposals"])
        if exp.get("mechanism") == "random_walk":
            right = [p for p in r["proposals"] if p["channel"] == sensor]
            out["right_mechanism"][name] = bool(right)
            out["added"][name] = any(p.get("accepted") for p in right)
            right = []
        else:
            right = [f for f in hits if f["family"] in exp.get("family", ()) and f["operator"] in exp.get("operator", ())
                     and f["signal"] in exp.get("signal", (f["signal"],))]
            out["right_mechanism"][name] = bool(right)
            out["added"][name] = any(f.get("added") for f in right)
        out["wrong_term_added"][name] = any(f.get("added") and not any(f is g for g in right) for f in hits)
        out["right_channel"][name] = located
    out["added_elsewhere"] = sorted({f["channel"] for f in r["found"] if f.get("added") and f["channel"] not in channels}
                                    | {p["channel"] for p in r["proposals"]
                                       if p.get("accepted") and p["channel"] not in channels})
    out["anything_added"] = bool(r.get("model_added"))
    out["unexplained_channels"] = sorted({u["channel"] for u in r["unexplained"]})
    return out


def trace_rates(results: list[dict]) -> dict:
    """Per case: right-channel, right-mechanism and added rates per effect; false additions and unexplained misfits."""
    out: dict = {}
    for case in dict.fromkeys(r["case"] for r in results):
        rs = [r for r in results if r["case"] == case]
        n = len(rs)
        d = {"seeds": n, "tracer_seconds": float(np.mean([r["tracer_seconds"] for r in rs])),
             "seconds_per_task": float(np.mean([r["seconds"] for r in rs])),
             "added_elsewhere": sum(bool(r["score"]["added_elsewhere"]) for r in rs) / n,
             "anything_added": sum(r["score"]["anything_added"] for r in rs) / n,
             "unexplained": sum(bool(r["score"]["unexplained_channels"]) for r in rs) / n}
        for key in ("right_channel", "right_mechanism", "added", "wrong_term_added"):
            for name in rs[0]["score"][key]:
                d[f"{key}.{name}"] = sum(r["score"][key][name] for r in rs) / n
        out[case] = d
    return out
