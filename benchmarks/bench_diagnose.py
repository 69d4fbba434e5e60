"""Benchmark: the residual diagnosis over a grid of seeds x extra effects (each at its registry
magnitude, alone) and clean passes: detection rate per effect (the right effect and sensor),
coefficient within 3 sigma of the truth, false alarms on clean data (issue 7's acceptance).
Run:  python benchmarks/bench_diagnose.py [--seeds 5] [--scenario pass] [--scale 1]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import streamest
from streamest.diagnosis import diagnose
from streamest.model.effects import REGISTRY


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--scenario", default="pass")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every effect's registry magnitude")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="streamest-bench-diagnose-"))
    effects = [None] + [n for n, e in REGISTRY.items() if e.target in ("accel", "gyro")]
    for name in effects:
        hits, within, alarms, t0 = 0, 0, 0, time.perf_counter()
        for seed in range(1, args.seeds + 1):
            path = tmp / f"{name}_{seed}.mcap"
            fx = [] if name is None else [f"{name}={REGISTRY[name].default * args.scale:g}"]
            streamest.simulate(args.scenario, path, seed=seed, effects=fx)
            try:
                r = diagnose([path])
            except ValueError as exc:
                print(f"  {name} seed {seed}: {exc}")
                continue
            if name is None:
                alarms += bool(r["found"])
                continue
            truth = r["truth_effects"][name]
            match = [f for f in r["found"] if f["effect"] == name]
            sensor_ok = match and (truth.get("sensor") in (None, "all")
                                   or truth["sensor"] in match[0]["sensors"])
            hits += bool(sensor_ok)
            if sensor_ok:
                zs = [c["z_truth"] for c in match[0]["coefficient"].values() if "z_truth" in c]
                within += bool(zs) and all(abs(z) < 3 for z in zs)
            alarms += len([f for f in r["found"] if f["effect"] != name])
            path.unlink()
        dt = (time.perf_counter() - t0) / args.seeds
        if name is None:
            print(f"clean: something added in {alarms} of {args.seeds} seeds ({dt:.0f} s per seed)")
        else:
            print(f"{name} x{args.scale:g} ({REGISTRY[name].default * args.scale:g} {REGISTRY[name].unit}): found "
                  f"with its sensor in {hits} of {args.seeds}, coefficient within 3 sigma in {within}, other "
                  f"effects added {alarms} ({dt:.0f} s per seed)")


if __name__ == "__main__":
    main()
