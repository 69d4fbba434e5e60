"""Start-up: `streamest --help`, `streamest info` on a small file, and the first replay's compile.

    python benchmarks/bench_startup.py [--runs 5]

Each command runs as a new process (as a user runs it), `--runs` times; the median and the worst
wall time are printed. The numba kernels are cached on disk (`cache=True`): the replay is timed
with an empty numba cache (the first run after install, compiling) and again with the cache it
left (every later run). Targets (issue 24): --help and info <= 0.5 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _wall(argv: list[str], env: dict | None = None) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed: {r.stderr.strip()[-300:]}")
    return dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per command (default %(default)s)")
    a = ap.parse_args()
    exe = [sys.executable, "-m", "streamest.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "small.mcap"
        subprocess.run(exe + ["simulate", "--hours", "0.01", "--seed", "1", "-o", str(rec)], check=True,
                       capture_output=True)
        print(f"{'command':<44} {'median s':>9} {'worst s':>8}")
        for label, argv in (("python -c 'import streamest'", [sys.executable, "-c", "import streamest"]),
                            ("streamest --help", exe + ["--help"]),
                            ("streamest info small.mcap", exe + ["info", str(rec)])):
            w = [_wall(argv) for _ in range(a.runs)]
            print(f"{label:<44} {statistics.median(w):>9.2f} {max(w):>8.2f}", flush=True)
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba-cache"))
        cold = _wall(exe + ["replay", str(rec), "--quiet"], env)
        warm = [_wall(exe + ["replay", str(rec), "--quiet"], env) for _ in range(max(1, a.runs // 2))]
        print(f"{'streamest replay small.mcap, empty cache':<44} {cold:>9.2f} {cold:>8.2f}")
        print(f"{'streamest replay small.mcap, cache warm':<44} {statistics.median(warm):>9.2f} {max(warm):>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
