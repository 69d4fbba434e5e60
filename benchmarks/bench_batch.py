"""Benchmark: the batch calibration of `mission` end to end (read, preprocess, select, Eq. 18/20
loop, inertia, leak, gyro check) on one core, with its accuracy against the simulation truth.

Targets (issue 3): <= 60 s and <= 2 GB; residual std after correction of the order of the paper's
Table 2; every Eq. 20 coefficient within 3 standard errors; c.m. within 1 mm at every spin rate.
Run:  python benchmarks/bench_batch.py [--recording FILE.mcap] [-o DIR]
(without --recording it first simulates `mission`, which is not counted in the batch time).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

import streamest
from streamest.telemetry.mcap_io import Recording


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording")
    ap.add_argument("-o", "--output")
    args = ap.parse_args()
    out = Path(args.output or tempfile.mkdtemp(prefix="streamest-bench-batch-"))
    out.mkdir(parents=True, exist_ok=True)
    path = Path(args.recording) if args.recording else out / "mission.mcap"
    if not args.recording:
        streamest.simulate("mission", path)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    r = streamest.batch(path, out / "report")
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"batch {path.name}: {r['counts']['intervals']} intervals ({r['counts']['iterated']} iterated), "
          f"{r['counts']['corrections']} correction round(s) in {wall:.1f} s; peak memory {rss:.0f} MB "
          f"(before: {rss0:.0f} MB)")
    rec = Recording(path)
    md = rec.metadata("streamest.simulation")
    if md is None:
        return
    print("\nresidual std, 1e-6 m/s^2 (paper Table 1 / Table 2: 2.2-6.7 / 1.7-4.9 iterated, 5.5-18.6 / 4.3-6.3 all)")
    print("        before it  before all  after it  after all  noise floor  max |z| of the Eq. 20 coefficients")
    worst = 0.0
    for n, a in r["accelerometers"].items():
        z = []
        for term, c in a["coefficients"].items():
            truth = md["apparent_hpt_coefficient_m_s2_per_bar"][n] if term == "hpt" else md["accel_errors"][n][term]
            z.append(abs(c["value"] - truth) / c["stderr"] if c["stderr"] else np.inf)
        worst = max(worst, max(z))
        b, f = a["std_before_m_s2"], a["std_after_m_s2"]
        print(f"  {n:<4} {b['iterated'] * 1e6:9.2f} {b['all'] * 1e6:10.2f} {f['iterated'] * 1e6:9.2f} "
              f"{f['all'] * 1e6:10.2f} {a['std_noise_floor_m_s2'] * 1e6:10.2f}   {max(z):.1f} "
              f"({', '.join(f'{x:.1f}' for x in z)})")
    st = rec.read_truth()["/truth/state"]
    errs = {}
    for iv in r["intervals"]:
        if not iv["iterated"]:
            continue
        sel = (st.t_s >= iv["start_s"]) & (st.t_s < iv["start_s"] + iv["duration_s"])
        w = np.array(iv["mean_rate_rad_s"])
        u = w / np.linalg.norm(w)
        e = np.array(iv["cm_m"]) - st.cm_m[sel].mean(axis=0)
        errs.setdefault(round(float(np.linalg.norm(w)), 2), []).append(np.linalg.norm(e - (e @ u) * u))
    print("\nc.m. error across the rate vector, mm, by spin rate (rad/s): interval max and plateau mean")
    for w in sorted(errs):
        print(f"  {w:5.2f}: n={len(errs[w]):3d} max {max(errs[w]) * 1e3:.2f} mean {np.mean(errs[w]) * 1e3:.2f}")
    print(f"\nworst coefficient |z| = {worst:.1f}; report in {out / 'report'}")


if __name__ == "__main__":
    main()
