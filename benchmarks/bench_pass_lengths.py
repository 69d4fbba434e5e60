"""The command chain on every pass length: simulate -> replay -> batch -> compare -> diagnose.

    python benchmarks/bench_pass_lengths.py [--hours 0.25,2,6] [-o DIR]

Each stage runs through the CLI, as tests/test_pass_lengths.py runs the 0.25 h and 2 h ones; this
adds the 6 h pass (minutes on 2 cores). Prints each stage's exit code and seconds, the error line
of a stage that refuses (a 0.25 h pass is shorter than one interval of the paper's method), and
whether every report page rendered.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from pass_chain import pages, run_chain  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", default="0.25,2,6", help="pass lengths, h (default %(default)s)")
    ap.add_argument("-o", "--output", type=Path, help="keep the chains' folders here (default: a temporary folder)")
    a = ap.parse_args()
    root = a.output or Path(tempfile.mkdtemp(prefix="streamest-pass-lengths-"))
    bad = 0
    print(f"{'hours':>6} {'stage':<9} {'exit':>4} {'seconds':>8}  note")
    for h in (float(x) for x in a.hours.split(",")):
        out = root / f"{h:g}h"
        res = run_chain(h, out)
        for name, r in res.items():
            err = r["stderr"].strip().splitlines()
            note = err[-1] if r["code"] and err else ""
            rendered = r.get("json", {}).get("outputs", {})
            if rendered.get("render_errors"):
                note = f"render errors: {rendered['render_errors']}"
                bad += 1
            if "Traceback" in r["stderr"] or r["code"] not in (0, 2):
                bad += 1
            print(f"{h:>6g} {name:<9} {r['code']:>4} {r['seconds']:>8.1f}  {note[:150]}", flush=True)
        print(f"{h:>6g} pages rendered: {', '.join(pages(out)) or 'none'}")
    print(f"folders in {root}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
