"""Monte Carlo consistency of the EKF: NEES of the rate and calibration states against the truth,
and NIS of the innovations, over many seeds (issue 4: NEES inside its 95 % chi-squared bounds on
at least 18 of 20 seeds). A thin layer over the campaign spec (streamest campaign).
Run:  python benchmarks/bench_consistency.py [--spec benchmarks/campaign_consistency_drawn.toml]
          [--engine local|dask] [--workers 2] [-o OUT]
"""

from __future__ import annotations

from pathlib import Path

import campaign_cli  # benchmarks/campaign_cli.py

HERE = Path(__file__).resolve().parent


def main() -> None:
    args = campaign_cli.parser(__doc__, HERE / "campaign_consistency.toml").parse_args()
    r, out = campaign_cli.run(args, "streamest-mc-")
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
    print(campaign_cli.footer(r, args, out))


if __name__ == "__main__":
    main()
