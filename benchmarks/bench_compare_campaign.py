"""compare over many seeds on real hardware (issue 21): the EKF-against-batch consistency per
parameter group, and the batch's inertia groups and scale factors against the truth.
Run:  python benchmarks/bench_compare_campaign.py [--spec benchmarks/campaign_realistic_compare.toml]
          [--workers 2] [-o OUT]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import streamest

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(HERE / "campaign_realistic_compare.toml"))
    ap.add_argument("--engine", default="local")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("-o", "--output", help="campaign folder (default: a new temporary one; reuse it to resume)")
    args = ap.parse_args()
    out = args.output or tempfile.mkdtemp(prefix="streamest-cmp-")
    r = streamest.campaign(args.spec, out, engine=args.engine, workers=args.workers)
    for name, g in r["aggregate"]["groups"].items():
        f = np.array(g["fraction_within_3sigma"], float)
        print(f"{name} x {g['tasks']} seeds: compare fraction_within_3sigma mean {f.mean():.3f}, "
              f"lowest {f.min():.3f}; at >= 0.95 on {int((f >= 0.95).sum())} of {len(f)}")
        for p, v in g["by_parameter"].items():
            v = np.array([x for x in v if x is not None], float)
            print(f"  {p:8s} mean {v.mean():.3f}, lowest {v.min():.3f}, >= 0.95 on {int((v >= 0.95).sum())} of {len(v)}")
        for kind in ("inertia_ratios", "accel_scale"):
            b = g.get(f"batch_{kind}_within_3sigma")
            if b:
                print(f"  batch {kind} against the truth: |z| <= 3 on {100 * b['fraction']:.1f} % of {b['count']}, "
                      f"worst |z| {b['worst_abs_z']:.1f}")
    print(f"{r['tasks']['computed']} tasks computed in {r['wall_s']:.0f} s on {args.workers} {args.engine} "
          f"worker(s); report in {out}")


if __name__ == "__main__":
    main()
