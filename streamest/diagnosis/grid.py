"""The diagnosis over a grid of seeds x undeclared effects: simulate, diagnose, score against the truth.

Shared by the CI grid test (tests/test_diagnose_grid.py) and the full benchmark
(benchmarks/bench_diagnose.py). The estimators never see the truth; only score() reads it.
"""

from __future__ import annotations

import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model import effects as fx

# name -> effect specs; the magnitudes are the registry's realistic ones unless stated.
CASES: dict[str, tuple[str, ...]] = {
    "clean": (),
    "thermal_lag": ("accel_thermal_lag",),
    "bus_voltage": ("accel_bias_bus_voltage",),
    "tilt_Y1": ("accel_misalignment:Y1=2e-3",),
    "thermal_lag+tilt_Y1": ("accel_thermal_lag", "accel_misalignment:Y1=2e-3"),
    # Below what a 6 h pass reveals (the report's detection limits): expected not found.
    "K2": ("accel_scale_quadratic",),
    "tilt_X3": ("accel_misalignment",),
    "gyro_scale": ("gyro_scale",),
}


@dataclass(frozen=True)
class Task:
    """One grid cell: case name, its effects, seed, scenario and length."""

    case: str
    effects: tuple[str, ...]
    seed: int
    scenario: str = "pass"
    hours: float | None = None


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
        for key, label in (("innovation_rms_m_s2", "rms_after_over_clean"),
                           ("residual_rms_m_s2", "batch_rms_after_over_clean")):
            after = r.get("after", {}).get(key)
            if after is not None and key in clean:
                out[label] = max(after[k] / clean[key][k] for k in after)
    return out


def run_task(task: Task, workdir: str | Path | None = None) -> dict:
    """Simulate one grid cell, diagnose it (both paths, the EKF before and after), score it."""
    from .. import api

    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        path = Path(tmp) / f"{task.case}_{task.seed}.mcap"
        t0 = time.perf_counter()
        api.simulate(task.scenario, path, seed=task.seed, effects=list(task.effects), hours=task.hours)
        r = api.diagnose(path, Path(tmp) / "dg")
        res = {"case": task.case, "seed": task.seed, "seconds": time.perf_counter() - t0,
               "found": [(f["path"], f["effect"], f["sensor"]) for f in r["found"]],
               "ekf_before": r["ekf"]["before"], "ekf_after": r["ekf"]["after"],
               "detection_limit": r.get("ekf_path", {}).get("detection_limit", {}), "report": r}
        res["score"] = score(r, task.effects)
    return res


def run_grid(tasks: list[Task], workers: int = 1, say=lambda _s: None) -> list[dict]:
    """Every task (in a process pool when workers > 1); the residual-after ratio against each seed's clean pass."""
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            results = list(ex.map(run_task, tasks))
    else:
        results = [run_task(t) for t in tasks]
    clean = {r["seed"]: r["report"]["before"] for r in results if r["case"] == "clean"}
    for r, t in zip(results, tasks):
        if t.seed in clean:
            r["score"] = score(r["report"], t.effects, clean[t.seed])
        say(f"{t.case} seed {t.seed}: found {r['found']} ({r['seconds']:.0f} s)")
        del r["report"]
    return results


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
        for key in ("rms_after_over_clean", "batch_rms_after_over_clean"):
            ratios = [r["score"][key] for r in rs if key in r["score"]]
            if ratios:
                d[f"worst_{key}"] = float(max(ratios))
        out[case] = d
    return out
