"""The command line the campaign benchmarks share: a spec, an engine, workers, a folder to resume in."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import streamest


def parser(doc: str, default_spec: Path) -> argparse.ArgumentParser:
    """--spec (default: default_spec), --engine, --workers, -o/--output."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--spec", default=str(default_spec))
    ap.add_argument("--engine", default="local")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("-o", "--output", help="campaign folder (default: a new temporary one; reuse it to resume)")
    return ap


def run(args: argparse.Namespace, prefix: str, spec: str | Path | None = None) -> tuple[dict, str]:
    """Run the campaign (spec: args.spec unless given) into args.output or a new temporary folder: (result, folder)."""
    out = args.output or tempfile.mkdtemp(prefix=prefix)
    return streamest.campaign(spec or args.spec, out, engine=args.engine, workers=args.workers), out


def footer(r: dict, args: argparse.Namespace, out: str) -> str:
    """The last line: what was computed, how long it took, where the report is."""
    return (f"{r['tasks']['computed']} tasks computed in {r['wall_s']:.0f} s on {args.workers} {args.engine} "
            f"worker(s); report in {out}")
