"""Benchmark: campaign throughput (tasks per minute) with 1 and 2 workers on the local engine and on
a local Dask cluster, and whether every run gives the same aggregate (issue 9).
Run:  python benchmarks/bench_campaign.py [--spec SPEC] [--workers 1,2] [--engines local,dask]
      (default spec: benchmarks/campaign_consistency.toml, 20 tasks of ~10 s on one core)
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import streamest

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(HERE / "campaign_consistency.toml"))
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--engines", default="local,dask")
    args = ap.parse_args()
    reference = None
    for engine in args.engines.split(","):
        for w in (int(x) for x in args.workers.split(",")):
            with tempfile.TemporaryDirectory(prefix="streamest-bench-campaign-") as out:
                r = streamest.campaign(args.spec, out, engine=engine, workers=w)
            agg = json.dumps({k: r["aggregate"][k] for k in ("groups", "failed")}, sort_keys=True)
            reference = reference or agg
            print(f"{engine:>6} x {w} worker(s): {r['tasks']['computed']} tasks in {r['wall_s']:.0f} s, "
                  f"{r['tasks_per_min']:.1f} tasks/min, {r['aggregate']['timing']['seconds_per_task']['mean']:.1f} s "
                  f"per task; aggregate {'identical to the first run' if agg == reference else 'DIFFERS'}")


if __name__ == "__main__":
    main()
