"""Benchmark: `compare` (EKF, RTS smoother and batch, interval by interval). Issue 6's acceptance on
`pass` and `case1` (EKF within 3 combined sigma of the batch on >= 95 % of the interval/parameter
pairs, every larger difference with its note) and its benchmark on `mission` (wall time and peak
memory; target <= 2 min, <= 3 GB), each in a child process for its own peak memory.
Run:  python benchmarks/bench_compare.py [--skip-mission]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import streamest

CHILD = ("import json, resource, sys, time, streamest\n"
         "t0 = time.perf_counter(); r = streamest.compare(sys.argv[1], sys.argv[2])\n"
         "c = r['consistency']\n"
         "print(json.dumps({'wall': time.perf_counter() - t0, 'rss_mb': resource.getrusage(resource.RUSAGE_SELF)"
         ".ru_maxrss / 1024, 'pairs': c['pairs'], 'within': c['within_3sigma'], 'fraction': c['fraction_within_3sigma'],"
         " 'smoother': c['smoother_fraction_within_3sigma'], 'groups': {g: [v['within_3sigma'], v['pairs']] for g, v in"
         " c['by_parameter'].items()}, 'larger': c['larger'][:6], 'nees': r.get('nees')}))")


def run(path: Path, out: Path) -> dict:
    """compare in a child process: its figures and peak memory."""
    p = subprocess.run([sys.executable, "-c", CHILD, str(path), str(out)], check=True, capture_output=True, text=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-mission", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="streamest-bench-compare-"))
    for scenario in ("pass", "case1") + (() if args.skip_mission else ("mission",)):
        path = streamest.simulate(scenario, tmp / f"{scenario}.mcap").path
        r = run(path, tmp / f"{scenario}_report")
        print(f"{scenario}: {r['within']} of {r['pairs']} pairs within 3 combined sigma ({r['fraction'] * 100:.1f} %, "
              f"smoother {r['smoother'] * 100:.1f} %); {r['wall']:.1f} s, peak {r['rss_mb']:.0f} MB")
        print("  by parameter: " + ", ".join(f"{g} {w}/{n}" for g, (w, n) in r["groups"].items()))
        for x in r["larger"]:
            print(f"  interval {x['interval']} {x['parameter']} z {x['z']:+.2f}: {x['note']}")
        if r["nees"]:
            print("  mean diagonal NEES per interval: " + ", ".join(
                f"{k} {v['mean_per_interval']:.1f}/{v['dof_per_interval']:.0f}" for k, v in r["nees"].items()
                if v["mean_per_interval"] is not None))


if __name__ == "__main__":
    main()
