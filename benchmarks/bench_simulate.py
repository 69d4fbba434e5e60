"""Benchmark: simulate and record the `mission` scenario, then read it back into columnar arrays.

Targets (issue 2): >= 3,000x real time on one core, peak memory <= 2 GB, read-back >= 1 M frames/s.
Run:  python benchmarks/bench_simulate.py [--scenario mission] [--hours H] [-o DIR]
Prints the figures (and JSON with --json); it is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from pathlib import Path

import streamest
from streamest.telemetry.mcap_io import Recording


def peak_rss_mb() -> float:
    """Peak resident memory of this process, MB (Linux ru_maxrss is in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="mission")
    ap.add_argument("--hours", type=float)
    ap.add_argument("-o", "--output", help="folder for the recording (default: a temporary folder)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    out = Path(args.output or tempfile.mkdtemp(prefix="streamest-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{args.scenario}.mcap"

    # Warm the compiled kernels so that the figure is the simulator's, not numba's compiler's.
    streamest.simulate("steady", out / "warm.mcap", hours=0.01)
    rss_before = peak_rss_mb()
    cpu0, t0 = time.process_time(), time.perf_counter()
    res = streamest.simulate(args.scenario, path, hours=args.hours)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    rss_sim = peak_rss_mb()

    t0 = time.perf_counter()
    tel = Recording(path).read()
    read_s = time.perf_counter() - t0
    n = len(tel.frames)
    rss_read = peak_rss_mb()
    t0 = time.perf_counter()
    n_span = sum(len(s.frames) for s in Recording(path).spans())
    span_s = time.perf_counter() - t0

    figures = {
        "scenario": args.scenario, "frames": res.frames, "telemetry_h": round(res.telemetry_s / 3600, 3),
        "simulate_wall_s": round(wall, 2), "simulate_cpu_s": round(cpu, 2),
        "realtime_factor": round(res.telemetry_s / wall, 0),
        "file_MB": round(path.stat().st_size / 1e6, 1),
        "peak_rss_MB_before": round(rss_before, 0), "peak_rss_MB_simulate": round(rss_sim, 0),
        "read_s": round(read_s, 3), "read_frames_per_s": round(n / read_s, 0),
        "peak_rss_MB_after_read": round(rss_read, 0),
        "spans_s": round(span_s, 3), "spans_frames_per_s": round(n_span / span_s, 0),
    }
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(f"simulate {args.scenario}: {res.frames} frames ({figures['telemetry_h']} h) in {wall:.1f} s wall, "
              f"{cpu:.1f} s CPU -> {figures['realtime_factor']:.0f}x real time; file {figures['file_MB']} MB")
        print(f"peak memory: {rss_sim:.0f} MB after simulating (of which {rss_before:.0f} MB before it started)")
        print(f"read back into columnar arrays: {n} frames in {read_s:.2f} s -> {n / read_s / 1e6:.2f} M frames/s "
              f"(peak memory then {rss_read:.0f} MB)")
        print(f"span by span (streaming): {n_span} frames in {span_s:.2f} s -> {n_span / span_s / 1e6:.2f} M frames/s")


if __name__ == "__main__":
    main()
