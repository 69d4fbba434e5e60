"""Benchmark: the residual diagnosis over the full grid of seeds x undeclared effects (issue 7's
acceptance), a thin layer over the campaign spec benchmarks/campaign_diagnose.toml: per case the
detection rate (right effect and sensor), the coefficient within 3 sigma of the truth, false
additions, the residual rms after against the clean model on clean data, and the detection
limits that say which realistic magnitudes a pass can reveal at all.
Run:  python benchmarks/bench_diagnose.py [--spec SPEC] [--seeds N] [--engine local|dask] [--workers 2] [-o OUT]
(--seeds 1: the grid's 14 cases on one seed, about 13 min on 2 quiet cores, for a quick look; the full grid's
10 seeds take about 2 h 20 min.)
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import campaign_cli  # benchmarks/campaign_cli.py
from streamest.effects import get

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = campaign_cli.parser(__doc__, HERE / "campaign_diagnose.toml")
    ap.add_argument("--seeds", type=int, help="seeds per case instead of the spec's (runs a copy of the spec)")
    args = ap.parse_args()
    spec = Path(args.spec)
    if args.seeds is not None:
        text, n = re.subn(r"(?m)^seeds\s*=.*$", f"seeds = {args.seeds}", spec.read_text(), count=1)
        if n != 1 or args.seeds < 1:
            raise SystemExit(f"bench_diagnose: error: --seeds {args.seeds}: {spec} has no 'seeds = ...' line to replace"
                             if n != 1 else f"bench_diagnose: error: --seeds {args.seeds}: expected at least 1")
        spec = Path(tempfile.mkdtemp(prefix="streamest-spec-")) / f"{spec.stem}_seeds{args.seeds}.toml"
        spec.write_text(text)
    r, out = campaign_cli.run(args, "streamest-grid-", spec)
    t = r["tasks"]
    rate = f" ({r['tasks_per_min']:.1f} tasks/min)" if r["tasks_per_min"] else ""
    print(f"{t['total']} tasks, {t['computed']} computed in {r['wall_s']:.0f} s on {args.workers} "
          f"{args.engine} worker(s){rate}; {t['failed']} failed\n")
    groups = r["aggregate"]["groups"]
    for case, d in groups.items():
        found = ", ".join(f"{k.split('.', 1)[1]} {v * 100:.0f} %" for k, v in d.items() if k.startswith("found."))
        within = ", ".join(f"{v * 100:.0f} %" for k, v in d.items() if k.startswith("within_3_sigma."))
        extra = f"; found {found}, coefficient within 3 sigma {within}" if found else ""
        print(f"{case:>28}: anything added in {d['anything_added']}/{d['seeds']}, other effects added "
              f"{d['false_additions']}{extra}; worst rms after / clean: EKF "
              f"{d.get('worst_rms_after_over_clean', float('nan')):.3f}, batch "
              f"{d.get('worst_batch_rms_after_over_clean', float('nan')):.3f}, torque "
              f"{d.get('worst_torque_rms_after_over_clean', float('nan')):.3f}")
    lim = next((d["detection_limit"] for d in groups.values() if d.get("detection_limit")), {})
    if lim:
        print("\ndetection limits (median over the clean seeds, the magnitude found 9 times in 10), per sensor:")
        for e, per in lim.items():
            print(f"  {e:>24} (realistic {abs(get(e).default):.1e}): " + " ".join(f"{s} {v:.1e}" for s, v in per.items()))
    print(f"\nreport: {r['outputs']['report']}")


if __name__ == "__main__":
    main()
