"""The whole command chain on one pass length, as a user runs it: simulate -> replay -> batch ->
compare -> diagnose, each through the CLI. Shared by tests/test_pass_lengths.py (0.25 h and 2 h)
and benchmarks/bench_pass_lengths.py (those and 6 h, with the time of each stage)."""

from __future__ import annotations

import contextlib
import io
import json
import time
from pathlib import Path

from streamest.cli import main

# The case a 2 h diagnosis once lost its results on (an undetermined detection limit in the report).
EFFECT = "accel_bias_bus_voltage=2e-5"
SEED = 13


def run_chain(hours: float, out: Path, seed: int = SEED) -> dict[str, dict]:
    """Each stage's exit code, seconds, stdout and stderr; the reports' JSON where a stage writes one."""
    out.mkdir(parents=True, exist_ok=True)
    rec = out / "pass.mcap"
    stages = {
        "simulate": ["simulate", "--scenario", "pass", "--hours", f"{hours:g}", "--seed", str(seed),
                     "--effect", EFFECT, "-o", str(rec)],
        "replay": ["replay", str(rec), "-o", str(out / "estimates.mcap"), "--quiet"],
        "batch": ["batch", str(rec), "-o", str(out / "batch"), "--quiet"],
        "compare": ["compare", str(rec), "-o", str(out / "compare"), "--quiet"],
        "diagnose": ["diagnose", str(rec), "-o", str(out / "diagnose"), "--quiet"],
    }
    results: dict[str, dict] = {}
    for name, argv in stages.items():
        so, se = io.StringIO(), io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            code = main(argv)
        results[name] = {"code": code, "seconds": time.perf_counter() - t0, "stdout": so.getvalue(),
                         "stderr": se.getvalue()}
        if code != 0 and name == "simulate":
            break
    for name, file in (("batch", "batch/batch.json"), ("compare", "compare/compare.json"),
                       ("diagnose", "diagnose/diagnose.json")):
        if (out / file).is_file() and name in results:
            results[name]["json"] = json.loads((out / file).read_text())
    return results


def pages(out: Path) -> dict[str, str]:
    """The rendered report pages of a chain's folder."""
    return {p: (out / p).read_text() for p in ("batch/report.txt", "compare/report.md", "diagnose/report.md")
            if (out / p).is_file()}
