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
