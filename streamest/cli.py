"""The `streamest` command: parse, call the Python API (streamest.api), print."""

from __future__ import annotations

import argparse
import json
import math

import os
import signal
import threading
import sys
import time
from pathlib import Path
import warnings
from typing import Callable, Sequence

from .version import __version__
from .defaults import DEMO_DIR, DEMO_HOURS
from .outputs import undetermined_as_dash


class _Api:
    """streamest.api, imported by the first command that uses it: `--help` needs none of numpy,
    the recordings or the estimators (0.25 s against 0.35 s on 2 quiet cores, 0.7 s against
    1.1 s loaded)."""

    def __getattr__(self, name: str):
        from . import api as _api

        return getattr(_api, name)


api = _Api()

# ConfigError, RecordingError and OutputError are ValueErrors: a one-line error, not a traceback.
EXPECTED_ERRORS = (FileNotFoundError, ValueError)


def _recovery_warning():
    from .telemetry.mcap_io import RecoveryWarning

    return RecoveryWarning


def _finite(text: str) -> float:
    """An argparse type: a finite number (NaN and inf are refused where they are parsed)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not > 0")
    return v


def _whole(lo: int, hi: int | None, meaning: str) -> Callable[[str], int]:
    """An argparse type: a whole number in [lo, hi]; `meaning` says what the range is."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{v} is out of range ({meaning})")
        return v
    return parse


_port = _whole(0, 65535, "0-65535; 0 picks a free port")
_workers = _whole(1, None, "give at least 1 worker")


def _os_error(exc: OSError) -> str:
    """An OS error in one line: the file or address, and the reason, without a traceback."""
    where = exc.filename if getattr(exc, "filename", None) else None
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{where}: {reason}" if where else reason


_WARNED: set[str] = set()


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings as the CLI's own one-line warnings (no source lines), each said once."""
    text = f"warning: {message}"
    if text not in _WARNED:
        _WARNED.add(text)
        print(text, file=sys.stderr if file is None else file)


def _progress(enabled: bool, label: str) -> Callable[[float], None] | None:
    """A one-line progress bar on stderr when it is a terminal."""
    if not enabled or not sys.stderr.isatty():
        return None
    t0 = time.perf_counter()

    def show(frac: float) -> None:
        n = int(30 * frac)
        sys.stderr.write(f"\r{label} [{'#' * n}{'.' * (30 - n)}] {100 * frac:5.1f}%  {time.perf_counter() - t0:6.1f} s")
        if frac >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show


def _print_json(data: object) -> None:
    print(json.dumps(data, indent=2, default=str))


def cmd_demo(args: argparse.Namespace) -> int:
    """streamest demo."""
    quiet = args.json or args.quiet
    res = api.demo(args.output, hours=args.hours, seed=args.seed, force=args.force,
                   progress=_progress(not quiet, "simulating"), echo=None if args.json else print,
                   stages=None if quiet else (lambda m: print(f"      ... {m}", file=sys.stderr)))
    if args.json:
        _print_json(res)
    else:
        print(f"outputs in {res['output_dir']}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """streamest simulate."""
    if args.list_effects:
        effects = api.list_effects()
        if args.json:
            _print_json(effects)
            return 0
        print(f"{'name':<26} {'target':<7} {'default':>9} {'plausible':>9}  {'unit':<14} {'sensor':<7} description")
        for e in effects:
            print(f"{e['name']:<26} {e['target']:<7} {e['default']:>9.3g} {e['plausible_max']:>9.3g}  {e['unit']:<14} "
                  f"{e['default_sensor']:<7} {e['description']}")
        print("\nuse: --effect NAME[:SENSOR][=VALUE]  (VALUE in the unit shown; omitted -> the default; |VALUE| above "
              "'plausible' needs --allow-extreme)")
        return 0
    if args.list_scenarios:
        print("\n".join(api.scenarios()))
        return 0
    if not args.output:
        raise ValueError("simulate needs -o/--output FILE.mcap")
    res = api.simulate(args.scenario, args.output, hours=args.hours, seed=args.seed, effects=args.effect,
                       body=args.body, world=args.world,
                       progress=_progress(not (args.json or args.quiet), "simulating"),
                       force=args.force, allow_extreme=args.allow_extreme, ideal=args.ideal,
                       hardware_seed=args.hardware_seed)
    s = res.summary()
    if args.json:
        _print_json(s)
    else:
        eff = ", ".join(f"{k}={v['value']:g}" + (f" on {v['sensor']}" if v.get("sensor") else "")
                        for k, v in s["effects"].items()) or "none"
        print(f"wrote {s['path']}: scenario {s['scenario']}, seed {s['seed']}, {s['frames']} frames "
              f"({s['telemetry_s'] / 3600:.2f} h) in {s['wall_s']:.1f} s ({s['realtime_factor']:.0f}x real time), "
              f"{s['firings']} thruster firings, extra effects: {eff}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """streamest info."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", _recovery_warning())
        d = api.info(args.file)
    for w in caught if not args.quiet else ():  # the damage is in the result too ("complete", "recovered")
        print(f"warning: {w.message}", file=sys.stderr)
    if args.json:
        _print_json(d)
    else:
        from .telemetry.info import format_info

        print(format_info(d))
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    """streamest batch."""
    say = _say(args)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", _recovery_warning())
        res = api.batch(args.files, args.output, body=args.body, model=args.model, progress=say, force=args.force)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    if args.json:
        _print_json(res)
    else:
        from .report.batch_report import tables

        try:
            text = tables(res)
        except (TypeError, ValueError):  # a null (undetermined) number: as a dash
            text = tables(undetermined_as_dash(res))
        print(text, end="")
        if args.output:
            print(f"report, figures and batch.json in {args.output}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """streamest replay."""
    res = api.replay(args.file, args.output, model=args.model, body=args.body, smooth=args.smooth, force=args.force,
                     progress=_progress(not (args.json or args.quiet), "filtering"))
    if args.json:
        _print_json(res)
        return 0
    import numpy as np

    res = undetermined_as_dash(res)  # a value the data did not determine (null) prints as a dash
    print(f"{args.file}: {res['frames']} frames filtered, {res['duplicates_dropped']} duplicates dropped")
    print("  rejected by the gate: " + ", ".join(f"{k} {v}" for k, v in res["rejected"].items()))
    print("  withheld (saturated, switch-on, manoeuvres): " + ", ".join(f"{k} {v}" for k, v in res["withheld"].items()))
    print("  mean NIS: " + ", ".join(f"{k} {v:.2f}" for k, v in res["nis"].items()))
    for name, v in res["final"].items():
        if "value" in v:
            print(f"  {name:<26} {np.array2string(np.array(v['value']), precision=6)} +- "
                  f"{np.array2string(np.array(v['sigma']), precision=6)}")
        else:
            print(f"  {name:<26} " + ", ".join(f"{k} {e['value']:.3g}+-{e['sigma']:.2g}" for k, e in v.items()))
    if res["not_yet_observed"]:
        print(f"  not yet observed (sigma > half its prior): {', '.join(res['not_yet_observed'])}")
    if "truth_check" in res:
        worst = max(((k, max(abs(z) for z in v["z"])) for k, v in res["truth_check"].items()), key=lambda kv: kv[1])
        print(f"  truth check (scoring only): largest |z| {worst[1]:.1f} ({worst[0]})")
    if "smoothed" in res:
        print(f"  smoothed: {res['smoothed']['samples']} samples (topics /smoothed/...)")
        tc = res["smoothed"].get("truth_check", {})
        for key, v in tc.items():
            print(f"    {key:<9} rate rms error " + " ".join(f"{e:.2e}" for e in v['rate_rms_error_rad_s']) + " rad/s, "
                  f"rms z {np.array2string(np.array(v['rate_rms_z']), precision=2)}")
    if args.output:
        print(f"  estimates in {res['output']}")
    return 0


def _estimator_options(p: argparse.ArgumentParser, model_note: str = "") -> None:
    """--model, --body, --force, --json, --quiet: the options of the report commands that run both estimators."""
    p.add_argument("--model", metavar="MODEL.toml", help=MODEL.replace(" (default", model_note + " (default"))
    p.add_argument("--body", help=BODY)
    p.add_argument("--force", action="store_true", help=FORCE_DIR)
    _common(p)


def _say(args: argparse.Namespace):
    """Progress messages on stderr unless --json or --quiet."""
    return None if args.json or args.quiet else (lambda m: print(m, file=sys.stderr))


def cmd_compare(args: argparse.Namespace) -> int:
    """streamest compare."""
    res = api.compare(args.files, args.output, body=args.body, model=args.model, progress=_say(args),
                      estimators=args.estimator or ("ekf",), force=args.force)
    if args.json:
        _print_json(res)
        return 0
    res = undetermined_as_dash(res)  # a value the data did not determine (null) prints as a dash
    c = res["consistency"]
    first, *others = res["estimates"]
    print(f"{len(res['intervals'])} intervals, {c['pairs']} interval/parameter pairs: {'EKF' if first == 'ekf' else first} "
          f"within 3 combined sigma of the batch for {c['within_3sigma']} ({c['fraction_within_3sigma'] * 100:.1f} %)"
          + "".join(f", {k} {c[f'{k}_fraction_within_3sigma'] * 100:.1f} %" for k in others
                    if c.get(f"{k}_fraction_within_3sigma") is not None))
    for g, v in c["by_parameter"].items():
        print(f"  {g:<8} {v['within_3sigma']:4d}/{v['pairs']:<4d} max |z| {v['max_abs_z']:.2f}")
    for x in c["larger"][:10]:
        print(f"  beyond 3 sigma: interval {x['interval']} {x['parameter']} z {x['z']:+.2f}: {x['note']}")
    print(f"report.md, compare.json and figures in {args.output}")
    return 0


def cmd_diagnose(args: argparse.Namespace) -> int:
    """streamest diagnose."""
    res = api.diagnose(args.files, args.output, body=args.body, model=args.model, ekf=not args.batch_only,
                       workers=args.workers,
                       progress=_say(args), force=args.force)
    if args.json:
        _print_json(res)
        return 0
    res = undetermined_as_dash(res)  # a value the data did not determine (null) prints as a dash
    print(f"{res['intervals']} intervals; found {len(res['found'])} effect(s)")
    if res.get("note"):
        print(f"  {res['note']}")
    for f in res["found"]:
        for s, c in f["coefficient"].items():
            print(f"  [{f['path']}] {f['effect']} on {s}: {c['value']:.4e} +- {c['sigma']:.2e} ({f['regressor']})")
        print(f"    {f['evidence']}")
    what = "batch residual rms" if res["intervals"] else "EKF innovation rms"
    for d in res.get("refused", []):
        print(f"  not added: {d['effect']} ({d['reason']})")
    for k in ("before", "after"):
        if "diverged" in res[k]:
            print(f"  EKF {k:<6} diverges: {res[k]['diverged']}")
            continue
        print(f"  {what} {k:<6} " + " ".join(
            f"{n} {v * 1e6:.2f}" for n, v in res[k]["residual_rms_m_s2"].items()) + "  (1e-6 m/s^2)")
    for k in ("before", "after"):
        if "nis" in res[k]:
            print(f"  EKF NIS {k:<6} " + " ".join(f"{n} {v:.3f}" for n, v in res[k]["nis"].items()))
    from .report.diagnose_report import unexplained_line

    for u in res.get("unexplained", []):
        print(f"  unexplained: {unexplained_line(u)}")
    for e, lim in res.get("ekf_path", {}).get("detection_limit", {}).items():
        print(f"  detection limit of {e} (realistic {res['ekf_path']['realistic_magnitude'][e]:.1e}): "
              + " ".join(f"{n} {v:.1e}" for n, v in lim.items()))
    if args.output:
        print(f"report.md, diagnose.json, model.toml and figures in {args.output}")
    return 0


def _campaign_bar(enabled: bool) -> Callable[[int, int, int], None] | None:
    """Tasks done, failed and remaining: a bar on a terminal, a line per task otherwise."""
    if not enabled:
        return None
    t0 = time.perf_counter()
    tty = sys.stderr.isatty()

    def show(done: int, failed: int, remaining: int) -> None:
        total = done + failed + remaining
        n = int(30 * (done + failed) / max(total, 1))
        line = (f"[{'#' * n}{'.' * (30 - n)}] {done} done, {failed} failed, {remaining} remaining "
                f"({time.perf_counter() - t0:.0f} s)")
        sys.stderr.write(("\r" + line) if tty else line + "\n")
        if tty and remaining == 0:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show


def cmd_campaign(args: argparse.Namespace) -> int:
    """streamest campaign."""
    res = api.campaign(args.spec, args.output, engine=args.engine, workers=args.workers, address=args.address,
                       progress=_campaign_bar(not (args.json or args.quiet)))
    if args.json:
        _print_json(res)
        return 0
    res = undetermined_as_dash(res)  # a value the data did not determine (null) prints as a dash
    t = res["tasks"]
    print(f"{res['campaign']}: {t['total']} tasks, {t['computed']} computed, {t['reused']} reused, {t['failed']} failed"
          + (f"; {res['tasks_per_min']:.1f} tasks/min" if res["tasks_per_min"] else ""))
    for f in res["aggregate"]["failed"]:
        print(f"  failed: {f['label']}: {f['error']}")
    for name, g in res["aggregate"]["groups"].items():
        if "nees" in g:
            print(f"  {name}: NEES inside its 95 % bounds on {g['nees']['pass_rate'] * 100:.0f} % of "
                  f"{g['tasks']} tasks (mean NEES/dof {g['nees']['mean_over_dof']:.2f})")
        elif "seeds" in g:
            found = ", ".join(f"{k.split('.', 1)[1]} {v * 100:.0f} %" for k, v in g.items() if k.startswith("found."))
            print(f"  {name}: anything added in {g['anything_added']}/{g['seeds']}" + (f"; found {found}" if found else ""))
        else:
            print(f"  {name}: {g['tasks']} tasks")
    print(f"report.md, summary.json and results/ in {args.output}")
    return 1 if t["failed"] else 0


def cmd_play(args: argparse.Namespace) -> int:
    """streamest play."""
    start_s, end_s = _window(args.window, open_ends=True) if args.window else (args.start, args.end)
    res = api.play(args.file, args.link, speed=args.speed, impair=args.impair, signing_key=args.signing_key,
                   seed=args.seed, start_s=start_s, end_s=end_s,
                   progress=_progress(not (args.json or args.quiet), f"playing at {args.speed:g}x"))
    if args.json:
        _print_json(res)
        return 0
    res = undetermined_as_dash(res)  # a value the data did not determine (null) prints as a dash
    imp = ", ".join(f"{k} {res[k]}" for k in ("lost", "duplicated", "reordered", "corrupted", "truncated", "unsigned",
                                               "forged") if res[k])
    print(f"{args.file}: {res['frames']} frames in {res['packets']} packets to {args.link} in {res['wall_s']:.1f} s"
          + (f"; impaired: {imp}" if imp else ""))
    return 0


def _window(text: str | None, open_ends: bool = False) -> tuple[float | None, float | None] | None:
    """--window START:END, seconds (with open_ends, either side may be empty: 600: or :1200)."""
    if text is None:
        return None
    try:
        a, b = (float(v) if (v.strip() or not open_ends) else None for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--window {text!r}: give START:END in seconds, e.g. 1.0:1.65") from None
    if any(v is not None and not math.isfinite(v) for v in (a, b)) or (a is not None and b is not None and b <= a):
        raise ValueError(f"--window {text!r}: START and END must be finite, START before END")
    return a, b


def cmd_import_csv(args: argparse.Namespace) -> int:
    """streamest import-csv."""
    res = api.import_csv(args.file, args.body, args.output, window_s=_window(args.window), column_map=args.map,
                         force=args.force)
    if args.json:
        _print_json(res)
        return 0
    res = undetermined_as_dash(res)  # a value the data did not determine (null) prints as a dash
    ff = res["free_flight"]
    print(f"{args.file}: {res['rows']} frames at {res['sample_rate_hz']:.1f} Hz, aux {', '.join(res['aux']) or 'none'}"
          f" -> {res['output']}")
    print(f"free flight ({ff['source']}): {ff['start_s']:.4f} to {ff['end_s']:.4f} s ({ff['duration_s']:.3f} s"
          + (f", ends at {ff['end_reason']}; triad at ["
             + ", ".join(f"{1e3 * v:.2f}" for v in ff["lever_arm_m"]) + "] mm from the c.m., "
             f"residual {ff['residual_rms_m_s2']:.2f} m/s^2 rms" if "lever_arm_m" in ff else "") + ")")
    return 0


def cmd_tumbling_report(args: argparse.Namespace) -> int:
    """streamest tumbling-report."""
    res = api.tumbling_report(args.files, args.truth, args.output, model=args.model, force=args.force,
                              progress=None if args.json or args.quiet else (lambda s: print(s, file=sys.stderr)))
    if args.json:
        _print_json(res)
    else:
        print((Path(res["outputs"]["report"]).read_text() if "outputs" in res else json.dumps(res, indent=1)))
    return 0


def cmd_monitor(args: argparse.Namespace) -> int:
    """streamest monitor."""
    from .live.views import terminal_view

    view = None if args.json or args.quiet else terminal_view(sys.stdout, sys.stdout.isatty())

    def ready(served: dict) -> None:
        if not args.quiet:  # stderr: with --json too, so that scripts know when the link is open
            print(f"listening on {args.link}" + "".join(f"; {k} at {v}" for k, v in served.items()), file=sys.stderr)

    def flushed(served: dict) -> None:
        ready(served)
        sys.stderr.flush()

    res = api.monitor(args.link, args.output, body=args.body, model=args.model, config=args.config,
                      signing_key=args.signing_key, exit_after_idle_s=args.exit_after_idle,
                      web_port=args.web, foxglove_port=args.foxglove, view=view, ready=flushed, force=args.force)
    if args.json:
        _print_json(res)
    else:
        res = undetermined_as_dash(res)  # a value the data did not determine (null) prints as a dash
        lk = res["link"]
        print(f"{res.get('frames', 0)} frames filtered; link: received {lk['received']}, lost {lk['lost']}, duplicates "
              f"{lk['duplicates']}, reordered {lk['reordered']}, bad crc {lk['bad_crc']}, bad signature "
              f"{lk['bad_signature']}" + (f"; estimates in {res['output']}" if res.get("output") else ""))
    if args.output and not res.get("output"):
        kept = " (the file already there is kept as it was)" if Path(args.output).exists() else ""
        print(f"streamest monitor: heard no telemetry on {args.link}; no recording written{kept}", file=sys.stderr)
    return 130 if res.get("interrupted") else 0


def cmd_regress(args: argparse.Namespace) -> int:
    """streamest regress."""
    from . import regression

    cases = regression.find_cases(args.cases or None, args.cases_dir)
    if not cases:
        raise ValueError(f"no replay cases in {regression.cases_dir(args.cases_dir)}: the cases are the source "
                         "tree's replay/ folder; run from the checkout or give --cases-dir DIR")
    results = []
    for case in cases:
        if args.accept:
            results.append({"case": case.name, "status": "accepted", "expected": str(regression.accept(case))})
            continue
        diffs = regression.check(case)
        results.append({"case": case.name, "status": "changed" if diffs else "unchanged", "differences": diffs})
    if args.json:
        _print_json({"cases": results, "changed": sum(r["status"] == "changed" for r in results)})
    else:
        for r in results:
            if r["status"] == "accepted":
                print(f"{r['case']}: accepted -> {r['expected']}")
            elif r["differences"]:
                print(f"{r['case']}: {len(r['differences'])} difference(s)")
                for d in r["differences"][:50]:
                    print(f"  {d}")
            elif not args.quiet:
                print(f"{r['case']}: unchanged")
    return 1 if any(r["status"] == "changed" for r in results) else 0


class _Parser(argparse.ArgumentParser):
    """A usage error in one line, as every other bad input (exit 2), pointing at --help for the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _Help(argparse.HelpFormatter):
    """Help with each option's default shown (where it has one and the text does not say it already)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if "%(default)" not in text and not (d is None or d is False or d == argparse.SUPPRESS or d == []) \
                and action.option_strings:
            text += " (default: %(default)s)"
        return text


# One convention for every command (docs/cli.md): -o is FILE.mcap for a recording and DIR for a
# report folder; --model is always the EKF/batch model file; --quiet always means no progress on
# stderr (results still print); a time range is always --window START:END, in seconds.
QUIET = "no progress on stderr (bars, stage messages, the live view); the results still print"
JSON = "print the results as JSON on stdout"
FORCE_FILE = "replace an existing output (the old one stays until the new one is complete)"
FORCE_DIR = "replace the results of an earlier run in the folder"
MODEL = ("EKF/batch model file, config/filter.toml's format (default: the model the recording's body names, e.g. "
         "filter_tumbling.toml for an imported tumbling-body log; else the built-in config/filter.toml)")
BODY = "body TOML (default: the body each recording carries)"


def _common(p: argparse.ArgumentParser, *, quiet: bool = True, json_: bool = True) -> None:
    if json_:
        p.add_argument("--json", action="store_true", help=JSON)
    if quiet:
        p.add_argument("--quiet", action="store_true", help=QUIET)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the streamest command."""
    p = _Parser(prog="streamest", formatter_class=_Help,
                                description="In-orbit calibration of a spacecraft's motion-sensing subsystem from "
                                            "streaming telemetry (Sloshsat FLEVO method). Conventions: docs/cli.md.")
    p.add_argument("--version", action="version", version=f"streamest {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    def command(name: str, help_text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help_text, description=help_text, formatter_class=_Help)

    d = command("demo", "the main job on the built-in default: simulate a pass and run everything on it")
    d.add_argument("-o", "--output", metavar="DIR", default=DEMO_DIR, help="output folder")
    d.add_argument("--hours", type=_positive, default=DEMO_HOURS, help="hours of telemetry (at most 240)")
    d.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    d.add_argument("--force", action="store_true", help="run into a folder that holds an earlier demo's outputs")
    _common(d)
    d.set_defaults(func=cmd_demo)

    s = command("simulate", "simulate a scenario and record it as MCAP")
    s.add_argument("--scenario", default="steady", help="built-in scenario name or TOML path")
    s.add_argument("--hours", type=_positive, help="hours of telemetry: cuts the scenario, or stretches a single "
                                                   "pass (default: the scenario's; at most 240)")
    s.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    s.add_argument("--effect", action="append", default=[], metavar="NAME[:SENSOR][=VALUE]",
                   help="switch on an extra effect (repeatable); see --list-effects")
    s.add_argument("--body", help="body TOML (default: the built-in config/sloshsat.toml)")
    s.add_argument("--world", help="simulation truth TOML (default: the scenario's, else config/sloshsat_sim.toml)")
    s.add_argument("--ideal", action="store_true",
                   help="an ideal unit: the drawing's axes, no drawn misalignment or gyro scale (default: a real unit)")
    s.add_argument("--hardware-seed", type=int, metavar="N",
                   help="draw the unit's misalignments and gyro scales with this seed (default: --seed)")
    s.add_argument("--list-effects", action="store_true", help="print the extra effects and exit")
    s.add_argument("--list-scenarios", action="store_true", help="print the built-in scenarios and exit")
    s.add_argument("-o", "--output", metavar="FILE.mcap", help="the recording to write (default: SCENARIO.mcap here)")
    s.add_argument("--force", action="store_true", help=FORCE_FILE)
    s.add_argument("--allow-extreme", action="store_true",
                   help="accept effect values beyond their plausible magnitude (stress tests; see --list-effects)")
    _common(s)
    s.set_defaults(func=cmd_simulate)

    bt = command("batch", "the paper's batch calibration: intervals, Eq. 18, Eq. 20, inertia, leak")
    bt.add_argument("files", nargs="+", metavar="FILE.mcap", help="recordings (several passes are calibrated together)")
    bt.add_argument("-o", "--output", metavar="DIR", help="report folder (report.txt, the figures and batch.json; "
                                                          "default: none, the results print)")
    bt.add_argument("--body", help=BODY)
    bt.add_argument("--model", metavar="MODEL.toml", help=MODEL + "; its registry effects join the Eq. 20 fit "
                                                                   "(e.g. diagnose's model.toml)")
    bt.add_argument("--force", action="store_true", help=FORCE_DIR)
    _common(bt)
    bt.set_defaults(func=cmd_batch)

    rp = command("replay", "run the streaming EKF over a recording (and the RTS smoother with --smooth)")
    rp.add_argument("file", metavar="FILE.mcap", help="a recording")
    rp.add_argument("-o", "--output", metavar="FILE.mcap", help="write the estimates as MCAP (topics /estimate/...; "
                                                                "default: none, the summary prints)")
    rp.add_argument("--model", metavar="MODEL.toml", help=MODEL)
    rp.add_argument("--body", help=BODY)
    rp.add_argument("--smooth", action="store_true", help="add the RTS smoother (topics /smoothed/...; about 2x the time)")
    rp.add_argument("--force", action="store_true", help=FORCE_FILE)
    _common(rp)
    rp.set_defaults(func=cmd_replay)

    cp = command("compare", "EKF, smoother and batch on the same recordings: one comparison report")
    cp.add_argument("files", nargs="+", metavar="FILE.mcap", help="recordings")
    cp.add_argument("--estimator", action="append", metavar="NAME",
                    help="an estimator that follows the pass (a module of streamest/estimators/), set against the batch; "
                         "repeat for several, the first gives the consistency tables (default: ekf, with its smoother)")
    cp.add_argument("-o", "--output", metavar="DIR", required=True, help="report folder (report.md, compare.json, "
                                                                          "figures)")
    _estimator_options(cp)
    cp.set_defaults(func=cmd_compare)

    dg = command("diagnose", "trace residuals to effects the model lacks, add them, before and after (batch "
                             "intervals and the EKF)")
    dg.add_argument("files", nargs="+", metavar="FILE.mcap", help="recordings")
    dg.add_argument("--batch-only", action="store_true", help="only the batch path (no EKF runs; quicker)")
    dg.add_argument("--workers", type=_workers, help="processes for the EKF path's candidate replays (default: all cores)")
    dg.add_argument("-o", "--output", metavar="DIR", help="report folder (report.md, diagnose.json, model.toml, "
                                                          "figures; default: none, the results print)")
    _estimator_options(dg, " to start from")
    dg.set_defaults(func=cmd_diagnose)

    ca = command("campaign", "Monte Carlo over seeds, effects and settings (or recordings), local or on Dask")
    ca.add_argument("spec", metavar="SPEC.toml", help="campaign spec (see docs/campaigns.md)")
    ca.add_argument("-o", "--output", metavar="DIR", required=True, help="campaign folder (results/, summary.json, "
                                                                          "report.md); rerun into it to resume")
    ca.add_argument("--engine", default="local", choices=("local", "dask"),
                    help="local (a process pool) or dask (a local cluster, or --address)")
    ca.add_argument("--workers", type=_workers, help="worker processes (default: all cores)")
    ca.add_argument("--address", help="join the running Dask scheduler at this address (tcp://host:8786)")
    _common(ca)
    ca.set_defaults(func=cmd_campaign)

    pl = command("play", "play a recording over a MAVLink link like a downlink (optionally impaired)")
    pl.add_argument("file", metavar="FILE.mcap", help="a recording (its truth is never sent)")
    pl.add_argument("--link", default="udpout:127.0.0.1:14550", help="where to send")
    pl.add_argument("--speed", type=_positive, default=1.0, help="x real time")
    pl.add_argument("--impair", help="loss=0.05,dup=0.01,reorder=0.02,delay=0.1,corrupt=0.01,truncate=0.01"
                                     "[,unsigned=..,forged=..] (fractions of packets; delay in s)")
    pl.add_argument("--signing-key", metavar="KEY_FILE", help="sign with the MAVLink 2 key in this file (32 raw bytes, "
                                                              "64 hex digits, or a passphrase line: its sha256)")
    pl.add_argument("--seed", type=int, default=0, help="seed of the impairments")
    pl.add_argument("--window", metavar="START:END", help="send only this range of recording time, s (either side "
                                                          "may be empty: 600: or :1200)")
    pl.add_argument("--start", type=_finite, help=argparse.SUPPRESS)  # before --window; kept for scripts
    pl.add_argument("--end", type=_finite, help=argparse.SUPPRESS)
    _common(pl)
    pl.set_defaults(func=cmd_play)

    mo = command("monitor", "run the EKF on a live MAVLink link: terminal view, web page, Foxglove, MCAP")
    mo.add_argument("--link", default="udpin:127.0.0.1:14550", help="where to listen")
    mo.add_argument("-o", "--output", metavar="FILE.mcap", help="record telemetry and estimates as they arrive "
                                                                "(default: no recording)")
    mo.add_argument("--force", action="store_true", help="replace an existing recording (only once telemetry has "
                                                         "arrived; until then it is written beside it)")
    mo.add_argument("--body", help="body TOML (default: the built-in config/sloshsat.toml)")
    mo.add_argument("--model", metavar="MODEL.toml", help=MODEL)
    mo.add_argument("--config", help="monitor settings TOML (default: the built-in config/monitor.toml)")
    mo.add_argument("--signing-key", metavar="KEY_FILE", help="accept only packets signed with the MAVLink 2 key in "
                                                              "this file (as play's --signing-key)")
    mo.add_argument("--web", type=_port, metavar="PORT", help="serve the live page on http://127.0.0.1:PORT (0: any free port)")
    mo.add_argument("--foxglove", type=_port, metavar="PORT", help="serve Foxglove's WebSocket protocol on 127.0.0.1:PORT")
    mo.add_argument("--exit-after-idle", type=_positive, metavar="S", help="end after S seconds without packets")
    _common(mo)
    mo.set_defaults(func=cmd_monitor)

    ic = command("import-csv", "import a CSV IMU log (plain or .gz) as a recording, by a column map")
    ic.add_argument("file", metavar="LOG.csv[.gz]", help="the log")
    ic.add_argument("--body", required=True, help="body TOML with an [import.csv] column map (e.g. config/tumbling_body.toml)")
    ic.add_argument("-o", "--output", metavar="FILE.mcap", help="the recording to write (default: LOG.mcap here)")
    ic.add_argument("--map", help="a TOML with the [import.csv] table, instead of the body's")
    ic.add_argument("--window", metavar="START:END", help="the free-flight window, s from the first row (default: detected)")
    ic.add_argument("--force", action="store_true", help=FORCE_FILE)
    _common(ic)
    ic.set_defaults(func=cmd_import_csv)

    tr = command("tumbling-report", "IMU offsets, body and object inertia over imported tumbling-body logs")
    tr.add_argument("files", nargs="+", metavar="FILE.mcap", help="imported logs, <set>__<config>__<LOG>.mcap "
                                                                  "(streamest import-csv)")
    tr.add_argument("--truth", required=True, help="the dataset's truth.toml (masses, the proof body; scoring)")
    tr.add_argument("-o", "--output", metavar="DIR", help="report folder (tumbling_report.md and .json; "
                                                          "default: none, the results print)")
    tr.add_argument("--model", metavar="MODEL.toml", help="EKF/batch model file, the rigid model (default: the built-in "
                                                          "config/filter_tumbling.toml)")
    tr.add_argument("--force", action="store_true", help=FORCE_DIR)
    _common(tr)
    tr.set_defaults(func=cmd_tumbling_report)

    rg = command("regress", "replay the recorded passes in replay/ and compare with their expected results")
    rg.add_argument("cases", nargs="*", help="case names (default: all)")
    rg.add_argument("--accept", action="store_true", help="record the current results as expected (intended change)")
    rg.add_argument("--cases-dir", metavar="DIR", help="the folder of cases (default: the source tree's replay/, "
                                                       "else ./replay)")
    _common(rg)
    rg.set_defaults(func=cmd_regress)

    i = command("info", "what a recording holds: duration, topics, rates, gaps, truth")
    i.add_argument("file", metavar="FILE.mcap", help="a recording")
    _common(i)
    i.set_defaults(func=cmd_info)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `streamest` console script."""
    args = build_parser().parse_args(argv)
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning
    _WARNED.clear()  # once per command
    on_term = None
    _RUNNING[0] = args.command
    if threading.current_thread() is threading.main_thread():
        on_term = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.func(args)
    except EXPECTED_ERRORS as exc:
        print(f"streamest {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a read-only disk, a port in use, a refused connection: the reason, not a traceback
        print(f"streamest {args.command}: error: {_os_error(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"streamest {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown
        if on_term is not None:
            signal.signal(signal.SIGTERM, on_term)


_RUNNING = ["?"]  # the command being run, for the SIGTERM line


def _terminate(_sig, _frame) -> None:
    """SIGTERM: remove the outputs in progress, keep every finished file, and exit 143 at once.

    Exiting here rather than raising: an exception raised by a signal handler can surface inside a
    compiled kernel's call (numba's dispatcher), which then crashes (seen: SIGSEGV in 1 of 6 tries)."""
    from .outputs import abandon_all

    abandon_all()
    try:
        print(f"streamest {_RUNNING[0]}: terminated (SIGTERM); outputs in progress removed, earlier files kept",
              file=sys.stderr)
        sys.stderr.flush()
        sys.stdout.flush()
    finally:
        os._exit(143)


if __name__ == "__main__":
    sys.exit(main())
