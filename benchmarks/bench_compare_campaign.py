"""compare over many seeds on real hardware (issue 21): the EKF-against-batch consistency per
parameter group, and the batch's inertia groups and scale factors against the truth.
Run:  python benchmarks/bench_compare_campaign.py [--spec benchmarks/campaign_realistic_compare.toml]
          [--workers 2] [-o OUT]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import campaign_cli  # benchmarks/campaign_cli.py

HERE = Path(__file__).resolve().parent


def main() -> None:
    args = campaign_cli.parser(__doc__, HERE / "campaign_realistic_compare.toml").parse_args()
    r, out = campaign_cli.run(args, "streamest-cmp-")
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
    print(campaign_cli.footer(r, args, out))


if __name__ == "__main__":
    main()
