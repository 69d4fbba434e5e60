"""Benchmark: the measured tumbling-body logs end to end (issue 8): import, replay, the residual
loop from the rigid model, and the report over all logs, with their times and the detection rate.

The logs stay in the dataset's folder (default ../shared/measured/tumbling-body, or
$STREAMEST_MEASURED); the imported recordings and reports go to a temporary folder or -o.
Run:  python benchmarks/bench_measured.py [-o OUT] [--data DIR]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

import streamest

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("STREAMEST_MEASURED", ROOT.parent / "shared" / "measured" / "tumbling-body"))
RIGID = ROOT / "config" / "filter_tumbling.toml"
ROTOR = "internal_rotor:flywheel_rad_s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="the dataset's folder (CSV logs and truth.toml)")
    ap.add_argument("-o", "--output", help="where the recordings and reports go (default: a temporary folder)")
    args = ap.parse_args()
    data = Path(args.data)
    if not data.is_dir():
        raise SystemExit(f"no measured data at {data}")
    out = Path(args.output or tempfile.mkdtemp(prefix="streamest-measured-"))
    out.mkdir(parents=True, exist_ok=True)
    truth = tomllib.loads((data / "truth.toml").read_text())["logs"]
    logs = sorted(p.name[:-len(".csv.gz")] for p in data.glob("*.csv.gz"))
    t_imp = t_rep = t_dg = 0.0
    recs, found, running, improved = [], 0, 0, 0
    for log in logs:
        t0 = time.perf_counter()
        rec = streamest.import_csv(data / f"{log}.csv.gz", "tumbling_body", out / f"{log}.mcap")["output"]
        t1 = time.perf_counter()
        streamest.replay(rec, model=RIGID)
        t2 = time.perf_counter()
        d = streamest.diagnose(rec, out / "diagnose" / log, model=RIGID)
        t3 = time.perf_counter()
        t_imp, t_rep, t_dg = t_imp + t1 - t0, t_rep + t2 - t1, t_dg + t3 - t2
        recs.append(rec)
        runs = truth[log]["flywheel_running_during_free_flight"]
        hit = any(f["effect"] == ROTOR for f in d["found"])
        running += runs
        found += hit and runs
        if hit:
            nb, na = (np.mean(list(d[k]["nis"].values())) for k in ("before", "after"))
            rb, ra = d["before"]["innovation_rms"], d["after"]["innovation_rms"]
            improved += bool(na < nb and np.mean([np.log(ra[s] / rb[s]) for s in rb]) < 0)
        print(f"{log:60s} flywheel {'runs' if runs else 'still'}; found {'yes' if hit else 'no ':3s} "
              f"({', '.join(f['effect'] for f in d['found']) or 'nothing'})", flush=True)
    t4 = time.perf_counter()
    r = streamest.tumbling_report(recs, data / "truth.toml", out / "report")
    t5 = time.perf_counter()
    n = len(logs)
    print(f"\n{n} logs: import {1e3 * t_imp / n:.0f} ms, replay {1e3 * t_rep / n:.0f} ms, diagnose "
          f"{1e3 * t_dg / n:.0f} ms per log; the report over all {t5 - t4:.1f} s")
    print(f"flywheel found in {found}/{running} logs where it runs ({100 * found / max(running, 1):.0f} %); "
          f"NIS and innovation rms both lower after in {improved} of those where it was added")
    for k, o in r["objects"]["batch"].items():
        print(f"  object {k:32s} diag error " + ", ".join(f"{100 * v:+.1f} %" for v in o["diag_error"])
              + f", principal axes {o['principal_axes_error_deg']:.1f} deg")
    print(f"outputs in {out}")


if __name__ == "__main__":
    main()
