"""Benchmark: the residual diagnosis over the full grid of seeds x undeclared effects (issue 7's
acceptance): per case the detection rate (right effect and sensor), the coefficient within 3 sigma
of the truth, false additions, the residual rms after against the clean model on clean data, and
the detection limits that say which realistic magnitudes a pass can reveal at all.
Run:  python benchmarks/bench_diagnose.py [--seeds 10] [--workers 2] [--cases clean,tilt_Y1] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from streamest.diagnosis import grid


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scenario", default="pass")
    ap.add_argument("--cases", default=",".join(grid.CASES), help="comma-separated, from " + ", ".join(grid.CASES))
    ap.add_argument("--json", help="write every task's result here")
    args = ap.parse_args()
    cases = [c for c in args.cases.split(",") if c]
    if "clean" not in cases:
        cases = ["clean"] + cases  # the reference for the residual-after ratio
    tasks = [grid.Task(c, grid.CASES[c], s, args.scenario)
             for s in range(args.first_seed, args.first_seed + args.seeds) for c in cases]
    t0 = time.perf_counter()
    results = grid.run_grid(tasks, args.workers, print)
    wall = time.perf_counter() - t0
    print(f"\n{len(tasks)} tasks in {wall:.0f} s on {args.workers} workers ({len(tasks) / wall * 60:.1f} tasks/min)\n")
    for case, d in grid.rates(results).items():
        found = ", ".join(f"{k.split('.', 1)[1]} {v * 100:.0f} %" for k, v in d.items() if k.startswith("found."))
        within = ", ".join(f"{v * 100:.0f} %" for k, v in d.items() if k.startswith("within_3_sigma."))
        extra = (f"; found {found}, coefficient within 3 sigma {within}" if found else "")
        print(f"{case:>22}: anything added in {d['anything_added']}/{d['seeds']}, other effects added "
              f"{d['false_additions']}{extra}; worst rms after / clean: EKF "
              f"{d.get('worst_rms_after_over_clean', float('nan')):.3f}, batch "
              f"{d.get('worst_batch_rms_after_over_clean', float('nan')):.3f} ({d['seconds_per_task']:.0f} s per task)")
    lim = {}
    for r in results:
        for e, per in r["detection_limit"].items():
            lim.setdefault(e, []).append(list(per.values()))
    print("\ndetection limits (median over tasks, the magnitude found 9 times in 10), per sensor:")
    from streamest.model.effects import get
    for e, rows in lim.items():
        med = np.median(np.array(rows), axis=0)
        print(f"  {e:>24} (realistic {abs(get(e).default):.1e}): " + " ".join(f"{v:.1e}" for v in med))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
