"""Monte Carlo consistency of the EKF: NEES of the rate and calibration states against the truth,
and NIS of the innovations, over many seeds (issue 4: NEES inside its 95 % chi-squared bounds on
at least 18 of 20 seeds). A thin layer over the campaign spec (streamest campaign).
Run:  python benchmarks/bench_consistency.py [--spec benchmarks/campaign_consistency_drawn.toml]
          [--engine local|dask] [--workers 2] [-o OUT]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import streamest

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(HERE / "campaign_consistency.toml"))
    ap.add_argument("--engine", default="local")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("-o", "--output", help="campaign folder (default: a new temporary one; reuse it to resume)")
    args = ap.parse_args()
    out = args.output or tempfile.mkdtemp(prefix="streamest-mc-")
    r = streamest.campaign(args.spec, out, engine=args.engine, workers=args.workers)
    for name, g in r["aggregate"]["groups"].items():
        n = g["nees"]
        print(f"{name} x {g['tasks']} seeds, NEES of {n['dof']} states: 95 % bounds [{n['bounds'][0]:.1f}, "
              f"{n['bounds'][1]:.1f}]")
        print("  NEES per seed: " + " ".join(f"{v:.1f}" for v in n["values"]))
        print(f"  inside the bounds: {n['pass_rate'] * g['tasks']:.0f} of {g['tasks']} (target >= 18 of 20); "
              f"mean NEES/dof {n['mean_over_dof']:.2f}")
        if "observed_nees" in g:
            o = g["observed_nees"]
            print(f"  over the observed states only (sigma < half the prior): inside on {o['pass_rate'] * 100:.0f} %, "
                  f"mean NEES/dof {o['mean_over_dof']:.2f}")
        if "extra_nees" in g:
            e = g["extra_nees"]
            print(f"  torque (not a calibration state): NEES inside its bounds on {e['pass_rate'] * 100:.0f} %")
        errs = g.get("errors", {})
        blocks = sorted({k.split("[")[0].rsplit(".", 1)[0] if "." in k.split("[")[0] else k.split("[")[0] for k in errs})
        for b in blocks:
            zs = [e["z"] for k, e in errs.items() if k.startswith(b + ".") or k.startswith(b + "[") or k == b]
            z = [abs(v) for zz in zs for v in zz if v is not None]
            if z:
                print(f"  {b}: {sum(v < 3 for v in z)} of {len(z)} final elements within 3 sigma "
                      f"({100 * sum(v < 3 for v in z) / len(z):.0f} %), worst |z| {max(z):.1f}")
        print("  mean NIS per sensor: " + " ".join(f"{s} {v['mean']:.2f}" for s, v in g["nis"].items()
                                                    if v["mean"] is not None))
    print(f"{r['tasks']['computed']} tasks computed in {r['wall_s']:.0f} s on {args.workers} {args.engine} "
          f"worker(s); report in {out}")


if __name__ == "__main__":
    main()
