"""Fuzz the decoders (MCAP reader, MAVLink parser, CSV importer, TOML loaders) with mutated inputs.

    python benchmarks/fuzz_decoders.py [--cases 100000] [--targets mcap,mavlink,csv,toml] [--seed 0]
                                       [--timeout 5] [--save DIR]

Each case mutates one of the target's seed inputs (tests/fuzz_targets.py: flips, sets, inserts,
deletes, cuts, splices, extreme length fields, format tokens) and runs the decoder on it. The
figures per decoder: cases tried, accepted, refused with a clear one-line error, crashes (any
other exception), hangs (longer than --timeout), and errors without a clear message (the right
type, but not naming the file). With --save, the first input of each distinct crash is kept.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fuzz_targets as F  # noqa: E402


class Hang(Exception):
    """A case ran past the timeout."""


def _alarm(_sig, _frame):
    raise Hang()


def run(name: str, cases: int, seed: int, timeout_s: float, save: Path | None) -> dict:
    """Run `cases` mutated inputs through one target; the figures."""
    target, seeds_of, tokens = F.TARGETS[name]
    seeds = seeds_of()
    rng = np.random.default_rng(seed)
    fig = Counter()
    crashes: dict[str, int] = {}
    signal.signal(signal.SIGALRM, _alarm)
    t0 = time.perf_counter()
    slowest = 0.0
    for k in range(cases):
        i = int(rng.integers(0, len(seeds)))
        data = F.mutate(seeds[i], rng, tokens)
        extra = {"cut": int(rng.integers(0, len(data) + 1))} if name == "mavlink" else \
            {"which": F.TOML_LOADER[i]} if name == "toml" else {}
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
        c0 = time.perf_counter()
        try:
            fig[target(data, **extra)] += 1
        except Hang:
            fig["hangs"] += 1
            _keep(save, name, "hang", data)
        except F.Unclear as exc:
            fig["unclear"] += 1
            where = traceback.extract_tb(exc.__cause__.__traceback__)[-1] if exc.__cause__ else None
            crashes.setdefault(f"unclear at {Path(where.filename).name}:{where.lineno}" if where else "unclear",
                               f"case {k}: {str(exc)[:160]}")
            _keep(save, name, f"unclear{len(crashes)}", data)
        except Exception as exc:  # what the fuzz is for: anything else is a crash
            fig["crashes"] += 1
            where = traceback.extract_tb(exc.__traceback__)[-1]
            key = f"{type(exc).__name__} at {Path(where.filename).name}:{where.lineno}"
            if key not in crashes:
                crashes[key] = f"case {k}: {str(exc)[:160]}"
                _keep(save, name, f"crash{len(crashes)}", data)
        else:
            pass
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        slowest = max(slowest, time.perf_counter() - c0)
    fig["refused_clearly"] = fig["refused"]
    wall = time.perf_counter() - t0
    return {"decoder": name, "cases": cases, **{k: fig[k] for k in ("accepted", "refused_clearly", "crashes",
                                                                   "hangs", "unclear")},
            "wall_s": wall, "cases_per_s": cases / wall, "slowest_case_s": slowest, "distinct": crashes}


def _keep(save: Path | None, name: str, label: str, data: bytes) -> None:
    if save is not None:
        save.mkdir(parents=True, exist_ok=True)
        p = save / f"{name}_{label}.bin"
        if not p.exists():
            p.write_bytes(data)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=100_000, help="cases per decoder (default %(default)s)")
    ap.add_argument("--targets", default=",".join(F.TARGETS), help="comma-separated (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="mutation seed (default %(default)s)")
    ap.add_argument("--timeout", type=float, default=5.0, help="a case longer than this is a hang, s (default %(default)s)")
    ap.add_argument("--save", type=Path, help="keep the first input of each distinct crash here")
    a = ap.parse_args()
    print(f"{'decoder':<8} {'cases':>8} {'accepted':>9} {'refused':>8} {'crashes':>8} {'hangs':>6} {'unclear':>8} "
          f"{'cases/s':>8} {'slowest':>8}")
    bad = 0
    for name in a.targets.split(","):
        r = run(name.strip(), a.cases, a.seed, a.timeout, a.save)
        print(f"{r['decoder']:<8} {r['cases']:>8} {r['accepted']:>9} {r['refused_clearly']:>8} {r['crashes']:>8} "
              f"{r['hangs']:>6} {r['unclear']:>8} {r['cases_per_s']:>8.0f} {r['slowest_case_s']:>7.2f}s", flush=True)
        for key, example in r["distinct"].items():
            print(f"    {key}  ({example})")
        bad += r["crashes"] + r["hangs"] + r["unclear"]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
