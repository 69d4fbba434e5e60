"""The Python API behind every command: `streamest.simulate(...)`, `streamest.info(...)`, ...

Each CLI subcommand is a thin layer over one function here, with the same options.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable

from .config.body import load_body
from .config.builtin import scenario_names
from . import effects as fx
from .live.run import monitor, play  # noqa: F401 (the live path's two ends, re-exported as the API)
from .outputs import check_dir, check_file, check_space, inputs_of, once_each, releasing
from .telemetry.info import format_info, info as _info
from .telemetry.mcap_io import Recording, open_recording

if TYPE_CHECKING:
    from .sim.simulator import SimulationResult

# The simulator (scipy.signal, numba), the estimators and the reports are imported where they are
# used, so that `streamest --help` and `streamest info` start in a fraction of a second.

from .defaults import DEMO_DIR, DEMO_HOURS  # noqa: E402  (the demo's folder and pass length, shown by --help)

DEMO_SCENARIO = "pass"
# The demo's undeclared effects, at realistic magnitudes: a thermal lag (the batch intervals find
# it) and a once-per-revolution sun heating of every sensor (only the EKF path sees it: an
# interval mean averages it out). A tilted axis is no longer one: the default filter carries every
# axis's tilt, as a real unit needs (config/filter.toml, issue 21).
DEMO_EFFECTS = ("accel_thermal_lag", "accel_sun_heating=1e-5")


@releasing
def simulate(scenario: str | Path = "steady", output: str | Path | None = None, *, hours: float | None = None,
             seed: int | None = None, effects: Iterable[str | fx.EffectSpec] = (),
             body: str | Path | None = None, world: str | Path | None = None,
             progress: Callable[[float], None] | None = None, force: bool = False,
             allow_extreme: bool = False, ideal: bool = False, hardware_seed: int | None = None) -> SimulationResult:
    """Simulate a scenario (built-in name or TOML path) and record it as MCAP at `output`.

    The unit is a real one (misaligned axes, gyro scale errors: sim/hardware.py) drawn per
    `hardware_seed` (default: the seed), or with `ideal` the drawing's.

    `effects` are extra effects as "NAME[:SENSOR][=VALUE]" strings (see `list_effects()`); a
    value beyond the effect's plausible magnitude is refused unless `allow_extreme`.
    `body`/`world` override the built-in config/sloshsat.toml and config/sloshsat_sim.toml.
    An existing `output` is replaced only with `force`, and only once the new one is complete.
    """
    from .sim.simulator import build

    sim = build(scenario, hours=hours, seed=seed, effects=effects, body=body, world=world,
                allow_extreme=allow_extreme, ideal=ideal, hardware_seed=hardware_seed)  # checks the effects' sensors, before the output
    if output is None:
        output = Path(f"{sim.scenario.name}.mcap")
    check_file(output, inputs=inputs_of([], scenario, body, world), force=force)
    check_space(output, sim.estimated_bytes())
    return sim.run(output, progress=progress)


def info(path: str | Path) -> dict:
    """Summary of a recording: frames, duration_s, topics {count, rate_hz}, gaps, has_truth."""
    return _info(path)


def list_effects() -> list[dict]:
    """The extra effects the simulator can inject: name, target, unit, default, description."""
    return fx.listing()


def scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    return scenario_names()


def summarise_recording(path: str | Path) -> dict:
    """Plateaus, events and sensor levels of a recording, from its telemetry alone (no truth)."""
    from .preprocess.pass_summary import summarise

    rec = Recording(path)
    return summarise(rec.read(), rec.body())


@releasing
def batch(recordings: str | Path | Iterable[str | Path], output_dir: str | Path | None = None, *,
          body: str | Path | None = None, model: str | Path | None = None,
          progress: Callable[[str], None] | None = None, force: bool = False) -> dict:
    """The paper's batch calibration over one or more recordings; writes the report when output_dir is given.

    model: a model file (the EKF's format, e.g. what diagnose writes): its registry effects join
    the joint Eq. 20 fit, reported under model_effects.
    Returns the results dictionary (keys documented in docs/method.md): intervals, accelerometers
    (std before/after, Eq. 20 coefficients with standard errors), inertia groups, leak, gyro_check.
    """
    from .interval_method.run import batch as _batch
    from .serialise import json_safe

    paths = once_each([recordings] if isinstance(recordings, (str, Path)) else recordings)
    if not paths:
        raise ValueError("batch needs at least one recording")
    if output_dir is not None:
        check_dir(output_dir, owned=("batch.json", "report.txt"), inputs=inputs_of(paths, body, model), force=force)
    raw = _batch(paths, load_body(body) if body is not None else None, progress=progress, model=model)
    result = json_safe({k: v for k, v in raw.items() if not k.startswith("_")})  # "_plots": the figures' data
    if output_dir is not None:
        from .report.batch_report import write

        result["outputs"] = write({**result, "_plots": raw["_plots"]}, output_dir)
    return result


@releasing
def import_csv(log: str | Path, body: str | Path, output: str | Path | None = None, *,
               window_s: tuple[float, float] | None = None, column_map: str | Path | None = None,
               force: bool = False) -> dict:
    """Import a CSV IMU log (plain or gzip) as a recording, by the body file's `[import.csv]` column map.

    The free-flight window is detected (`[import.free_flight]`) unless `window_s` = (start, end),
    seconds from the log's first row, is given; output defaults to the log's name with .mcap.
    Returns the import metadata: source sha256, rows, sampling, free_flight {start_s, end_s, ...}.
    """
    from .importer import import_csv as _import

    if output is None:
        name = Path(log).name
        output = Path(name[:-len(".csv.gz")] if name.endswith(".csv.gz") else Path(name).stem).with_suffix(".mcap")
    check_file(output, inputs=inputs_of([log], body, column_map), force=force)
    return _import(log, body, output, window_s=window_s, column_map=column_map)


@releasing
def tumbling_report(recordings: Iterable[str | Path], truth: str | Path, output_dir: str | Path | None = None, *,
                    model: str | Path | None = None, progress: Callable[[str], None] | None = None,
                    force: bool = False) -> dict:
    """Offsets, whole-body and object inertia over imported tumbling-body logs, against truth.toml.

    Each recording (named <set>__<config>__<LOG>.mcap, as the dataset's files) goes through the
    EKF with the flywheel in its state (the rigid model, default config/filter_tumbling.toml, plus
    internal_rotor:flywheel_rad_s); J_r is calibrated on the proof body (docs/method.md).
    """
    from .report.tumbling_report import write
    from .workflows.tumbling import report

    recordings = once_each(recordings)
    if output_dir is not None:
        check_dir(output_dir, owned=("tumbling_report.json", "tumbling_report.md"),
                  inputs=inputs_of(recordings, truth, model), force=force)
    r = report([Path(r) for r in recordings], truth, output_dir, model, progress or (lambda _s: None))
    return write(r, output_dir) if output_dir is not None else r


@releasing
def replay(recording: str | Path, output: str | Path | None = None, *, model: str | Path | None = None,
           body: str | Path | None = None, smooth: bool = False,
           progress: Callable[[float], None] | None = None, force: bool = False) -> dict:
    """Run the streaming EKF causally over a recording; write the /estimate/ recording when output is given.

    Returns frames, rejected, withheld, nis, final.<state> = {value, sigma}, not_yet_observed, and
    truth_check.<state> = {error, sigma, z} when the recording carries simulation truth. smooth=True
    adds the RTS smoother (topics /smoothed/<block>, and "smoothed" in the result).
    """
    if output is not None:
        check_file(output, inputs=inputs_of([recording], body, model), force=force)
    return _replay_run(recording, output, model, body, smooth, progress)[1]


def _replay_run(recording, output, model, body, smooth, progress) -> tuple:
    """replay()'s work after its checks: (the EkfRun, the JSON-safe summary); the demo reuses the run."""
    from .ekf.output import summary, write_estimates
    from .ekf.replay import replay as _replay
    from .serialise import json_safe

    # The bar covers the summary (truth check) and the estimate recording too: a third of a 6 h replay's time.
    share = 0.65 if output is not None else 0.95
    run = _replay(recording, model, load_body(body) if body is not None else None,
                  progress=(lambda f: progress(share * f)) if progress else None, smooth=smooth)
    result = summary(run, Recording(recording))
    if progress:
        progress(0.7 if output is not None else 1.0)
    if output is not None:
        result["output"] = str(write_estimates(run, output, (lambda f: progress(0.7 + 0.3 * f)) if progress else None))
    return run, json_safe(result)


@releasing
def compare(recordings: str | Path | Iterable[str | Path], output_dir: str | Path | None = None, *,
            body: str | Path | None = None, model: str | Path | None = None,
            estimators: Iterable[str] = ("ekf",), progress: Callable[[str], None] | None = None,
            force: bool = False) -> dict:
    """The estimators that follow the pass (default: the EKF and its RTS smoother; any of
    `streamest.estimators.names()`) against the batch on the same recordings, interval by interval;
    the report when output_dir is given.

    Returns estimates (the traces compared), intervals[] (per parameter: batch and each trace
    {value, sigma}, z_<trace>_batch, and truth/error on simulated data), consistency (pairs,
    within_3sigma, fraction_within_3sigma for the first trace and <trace>_fraction_within_3sigma
    for the others, by_parameter, larger[] with notes), nees and rms_error_against_truth.
    """
    from .report.compare_report import write
    from .serialise import json_safe
    from .workflows.compare import compare as _compare

    from . import estimators as registry

    paths = once_each([recordings] if isinstance(recordings, (str, Path)) else recordings)
    if not paths:
        raise ValueError("compare needs at least one recording")
    for name in estimators:  # a name that is not one is refused before any output is touched
        registry.get(name)
    if output_dir is not None:
        check_dir(output_dir, owned=("compare.json", "report.md"), inputs=inputs_of(paths, body, model), force=force)
    r = _compare(paths, load_body(body) if body is not None else None, model, progress=progress,
                 estimators=tuple(estimators))
    if output_dir is not None:
        return write(r, output_dir)
    return json_safe({k: v for k, v in r.items() if not k.startswith("_")})


@releasing
def diagnose(recordings: str | Path | Iterable[str | Path], output_dir: str | Path | None = None, *,
             body: str | Path | None = None, model: str | Path | None = None, ekf: bool = True,
             progress: Callable[[str], None] | None = None, force: bool = False, workers: int | None = None) -> dict:
    """Trace residuals to effects the model lacks, add them, report before and after.

    Two paths: the batch intervals' joint Eq. 20 fit (F-tests) and the EKF with each candidate
    effect in its state (chi-squared tests); ekf=False runs the batch path alone. Returns found[]
    (path, effect, sensor, regressor, coefficient {value, sigma}, evidence), before and after
    (residual_rms_m_s2.<sensor> of the batch intervals; nis and innovation_rms_m_s2 of the EKF),
    ekf_path.detection_limit (per effect and sensor, the magnitude this pass reveals 9 times in
    10), and with output_dir the model file (accepted by replay and batch), report.md and figures.
    workers: processes for the EKF path's candidate replays (default: all cores).
    """
    from .report.diagnose_report import write
    from .workflows.diagnosis import diagnose as _diagnose
    from .workflows.diagnosis.run import model_for

    paths = once_each([recordings] if isinstance(recordings, (str, Path)) else recordings)
    if not paths:
        raise ValueError("diagnose needs at least one recording")
    if output_dir is not None:
        check_dir(output_dir, owned=("diagnose.json", "report.md", "model.toml", "model_registry.toml"),
                  inputs=inputs_of(paths, body, model),
                  force=force)
    b = load_body(body) if body is not None else None
    r = _diagnose(paths, output_dir, b, model_for(model, paths[0], b), progress=progress,
                  ekf=ekf, workers=workers if workers is not None else (os.cpu_count() or 1))
    if output_dir is not None:
        return write(r, output_dir)
    return {k: v for k, v in r.items() if not k.startswith("_")}


@releasing
def trace_pass(recording: str | Path, model_output: str | Path | None = None, *, body: str | Path | None = None,
               model: str | Path | None = None, progress: Callable[[str], None] | None = None) -> dict:
    """The residual tracer alone on one pass: signals that explain its residuals (batch intervals, the
    spin-axis torque, the EKF's innovations), added to the model file and verified, and what stays unexplained.

    Returns found[] (channel, signal, meaning, family, operator, coefficient, z, path, added),
    not_carried, proposals (random walks), refused, unexplained (with signatures), before/after NIS
    and innovation rms; with model_output, the model file written there (docs/method.md, the tracer).
    """
    from .serialise import json_safe
    from .workflows.diagnosis.run import model_for, trace_pass as _trace

    if model_output is not None:
        check_file(model_output, inputs=inputs_of([recording], body, model))
    b = load_body(body) if body is not None else None
    return json_safe(_trace(recording, model_for(model, recording, b), b, progress=progress,
                            out_model=Path(model_output) if model_output is not None else None))


@releasing
def campaign(spec: str | Path, output_dir: str | Path, *, engine: str = "local", workers: int | None = None,
             address: str | None = None, progress: Callable[[int, int, int], None] | None = None) -> dict:
    """Run a campaign spec (TOML: scenarios x cases x settings x seeds, or recordings) into output_dir.

    engine "local" (a process pool of `workers`, default all cores) or "dask" (a local cluster of
    `workers`, or the running one at `address`). Resumable: a task whose result is stored under
    its key is not run again. progress(done, failed, remaining) after each task. Returns tasks
    {total, computed, reused, failed}, aggregate {groups, failed, timing}, wall_s, tasks_per_min
    and outputs {report, figures}; output_dir also holds summary.json, tasks.json and results/.
    """
    from .report.campaign_report import write
    from .workflows.campaigns import campaign as _campaign

    check_dir(output_dir, inputs=[spec], force=True)  # a folder with results is resumed, not refused
    summary = _campaign(spec, output_dir, engine, workers, address, progress)
    summary["outputs"] = write(summary, output_dir)
    return summary


@releasing
def demo(output_dir: str | Path = DEMO_DIR, *, hours: float = DEMO_HOURS, seed: int | None = None,
         progress: Callable[[float], None] | None = None, echo: Callable[[str], None] | None = print,
         force: bool = False, stages: Callable[[str], None] | None = None) -> dict:
    """The main job on the built-in default: simulate a pass, summarise it, batch-calibrate it, run the
    EKF and smoother over it, compare recursive against batch, diagnose the same pass with
    effects no estimator declares, run a small campaign (the EKF's consistency over seeds), and
    play part of the pass over a loopback MAVLink link into the live monitor.

    Outputs go to `output_dir` (default ./streamest-demo, whose earlier outputs are replaced; another
    folder holding a demo's recording needs force). `stages` gets the steps' own progress messages.
    """
    import time

    from .sim.scenario import check_hours

    t_start = time.perf_counter()
    check_hours(hours)
    out = Path(output_dir)
    check_dir(out, owned=(f"{DEMO_SCENARIO}.mcap",), force=force or out == Path(DEMO_DIR))
    out.mkdir(parents=True, exist_ok=True)
    if not (out / ".gitignore").exists():  # 160 MB of outputs that a checkout's git must not offer to commit
        (out / ".gitignore").write_text("# written by streamest demo: its outputs are not source\n*\n")
    log: dict[str, list[str]] = {}  # what each step printed, for the front page
    step = ["simulate"]

    def say(line: str) -> None:
        if echo is not None:
            echo(line)
        log.setdefault(step[0], []).append(line)

    def at(key: str) -> None:
        step[0] = key

    from .ekf.filter import kernels_cached

    ticker = None
    if not kernels_cached():  # the first run after installing: say so, and never go silent for minutes
        ticker = stages or echo
        say("first run after installing: numba compiles the kernels as the steps need them (a few minutes more, "
            "once; later runs load them from its cache); each step tells its time every 20 s meanwhile")
    path = out / f"{DEMO_SCENARIO}.mcap"
    say(f"[1/8] simulate: scenario {DEMO_SCENARIO!r}, {hours:g} h of 30 Hz MSS telemetry -> {path}")
    sim = simulate(DEMO_SCENARIO, path, hours=hours, seed=seed, progress=progress, force=True)
    s = sim.summary()
    say(f"      {s['frames']} frames in {s['wall_s']:.1f} s wall ({s['realtime_factor']:.0f}x real time), "
        f"{s['firings']} thruster firings")
    at("summarise")
    say("[2/8] summarise the recording (telemetry only, no truth)")
    inf = info(path)
    summ = summarise_recording(path)
    from .report.pass_summary import format_summary

    say(format_info(inf))
    say(format_summary(summ))
    from .report.batch_report import headline

    def batch_step() -> dict:
        bres = batch(path, out / "batch", force=True, progress=stages)
        say(headline(bres))
        return bres

    kept: dict = {}  # the EKF run with its smoother, for compare (the same recording and model)

    def replay_step() -> dict:
        run, eres = _replay_run(path, out / "estimates.mcap", None, None, True, None)
        kept[str(path)] = run
        f = eres["final"]
        ir = f.get("inertia_ratios", {})
        say(f"      {eres['frames']} frames; A/C = {ir['A_over_C']['value']:.4f} +- {ir['A_over_C']['sigma']:.4f}, "
            f"B/C = {ir['B_over_C']['value']:.4f} +- {ir['B_over_C']['sigma']:.4f}; rate sigma "
            f"{max(f['rate_rad_s']['sigma']):.1e} rad/s; mean NIS {min(eres['nis'].values()):.2f}-{max(eres['nis'].values()):.2f}")
        if "truth_check" in eres:
            z = max(max(abs(v) for v in c["z"]) for c in eres["truth_check"].values())
            say(f"      against the simulation truth (scoring only): largest |z| {z:.1f}")
            tc = eres.get("smoothed", {}).get("truth_check", {})
            if tc:
                say("      rate rms error over the pass: filtered "
                    f"{max(tc['filtered']['rate_rms_error_rad_s']):.1e}, smoothed "
                    f"{max(tc['smoothed']['rate_rms_error_rad_s']):.1e} rad/s")
        return eres

    def compare_step() -> dict:
        from .report.compare_report import write
        from .workflows.compare import compare as _compare

        prior = bres if "error" not in bres else None  # the batch step's results, when it had any
        cres = write(_compare([path], None, None, progress=stages, batch_result=prior, runs=kept), out / "compare")
        c = cres["consistency"]
        say(f"      {c['pairs']} interval/parameter pairs: EKF within 3 combined sigma of the batch for "
            f"{c['fraction_within_3sigma'] * 100:.1f} %, smoother {c['smoother_fraction_within_3sigma'] * 100:.1f} %; "
            f"{len(c['larger'])} larger difference(s), each with its note in the report")
        return cres

    fx_path = out / f"{DEMO_SCENARIO}_undeclared.mcap"

    def diagnose_step() -> dict:
        simulate(DEMO_SCENARIO, fx_path, hours=hours, seed=seed, effects=list(DEMO_EFFECTS), force=True)
        dres = diagnose(fx_path, out / "diagnose", force=True, progress=stages)
        for f in dres["found"]:
            for sensor, c in f["coefficient"].items():
                say(f"      found ({f['path']} path) {f['effect']} on {sensor}: {c['value']:.3e} +- {c['sigma']:.1e} "
                    f"({f['regressor']})")
        if not dres["found"]:
            say("      nothing significant")
        b0, b1 = dres["before"]["residual_rms_m_s2"], dres["after"]["residual_rms_m_s2"]
        say("      batch residual rms, 1e-6 m/s^2: " + ", ".join(f"{n} {b0[n] * 1e6:.1f} -> {b1[n] * 1e6:.1f}" for n in b0))
        if "ekf" in dres:
            z0, z1 = (dres["ekf"][k].get("truth_check_max_abs_z", {}) for k in ("before", "after"))
            if z0:
                say("      EKF's largest |z| against the truth, before -> after: "
                    + ", ".join(f"{k} {z0[k]:.1f} -> {z1.get(k, float('nan')):.1f}" for k in z0))
        return dres

    spec = out / "campaign" / "spec.toml"

    def campaign_step() -> dict:
        spec.parent.mkdir(exist_ok=True)
        spec.write_text(DEMO_CAMPAIGN.format(seeds=DEMO_CAMPAIGN_SEEDS))
        kres = campaign(spec, spec.parent, progress=None if stages is None else (
            lambda done, failed, left: stages(f"campaign: {done} done, {failed} failed, {left} remaining")))
        for name, g in kres["aggregate"]["groups"].items():
            n = g["nees"]
            say(f"      {name}: NEES of {n['dof']} states inside its 95 % bounds on {n['pass_rate'] * g['tasks']:.0f} of "
                f"{g['tasks']} seeds (mean NEES/dof {n['mean_over_dof']:.2f}); {kres['tasks_per_min'] or 0:.0f} tasks/min on "
                f"{kres['workers']} workers")
        return kres

    live_start = min(1000.0, 0.25 * hours * 3600)
    live_window = (live_start, min(live_start + 600.0, hours * 3600))

    def live_step() -> dict:
        import numpy as np

        from .ekf.output import flat_final
        from .ekf.output import summary as ekf_summary
        from .ekf.replay import replay as ekf_replay
        from .live.loopback import loopback

        ref = ekf_summary(ekf_replay(path, window_s=live_window))
        a, b = live_window
        clean, _ = loopback(path, [{"start_s": a, "end_s": b}], {"output": out / "live.mcap", "force": True})
        diff = max(abs(x - y) for x, y in zip(flat_final(clean["final"]), flat_final(ref["final"])))
        say(f"      loss-free: {clean['frames']} frames, estimates equal replay's within {diff:.1e}; processing latency p50 "
            f"{clean['link']['latency'].get('p50_ms', float('nan')):.1f} ms, p99 {clean['link']['latency'].get('p99_ms', float('nan')):.1f} ms")
        bad, (sent,) = loopback(path, [{"start_s": a, "end_s": b, "impair": DEMO_IMPAIR, "seed": 1}])
        lk = bad["link"]
        z = np.abs(np.array(flat_final(bad["final"])) - flat_final(ref["final"])) / np.maximum(flat_final(ref["final"], "sigma"), 1e-300)
        say(f"      impaired ({DEMO_IMPAIR}): {sent['packets']} packets sent; lost {lk['lost']}, duplicates {lk['duplicates']}, "
            f"reordered {lk['reordered']}, bad CRC {lk['bad_crc']}, truncated {lk['truncated']}; final estimates within "
            f"{z.max():.2f} sigma of the loss-free ones")
        return {"clean": clean, "impaired": bad, "max_abs_diff_clean": diff, "max_z_impaired": float(z.max())}

    at("batch")
    say(f"[3/8] batch calibration (the paper's interval method) -> {out / 'batch'}")
    bres = _demo_step("batch", say, batch_step, ticker)
    at("replay")
    say(f"[4/8] streaming EKF and RTS smoother -> {out / 'estimates.mcap'}")
    eres = _demo_step("replay", say, replay_step, ticker)
    at("compare")
    say(f"[5/8] recursive against batch, interval by interval -> {out / 'compare' / 'report.md'}")
    cres = _demo_step("compare", say, compare_step, ticker)
    at("diagnose")
    say(f"[6/8] diagnose: the same pass with effects no estimator declares ({', '.join(DEMO_EFFECTS)}) "
        f"-> {out / 'diagnose'}")
    dres = _demo_step("diagnose", say, diagnose_step, ticker)
    at("campaign")
    say(f"[7/8] campaign: the EKF's consistency over {DEMO_CAMPAIGN_SEEDS} seeds of a short steady pass "
        f"({spec}; rerun it with streamest campaign) -> {out / 'campaign' / 'report.md'}")
    kres = _demo_step("campaign", say, campaign_step, ticker)
    at("live")
    say(f"[8/8] live: {live_window[1] - live_window[0]:.0f} s of the pass played over loopback UDP (MAVLink 2) at 100x into "
        f"the monitor, loss-free and impaired -> {out / 'live.mcap'} (watch one: streamest monitor --web 8000, "
        f"then streamest play)")
    lres = _demo_step("live", say, live_step, ticker)
    at("total")
    say(f"demo: {time.perf_counter() - t_start:.0f} s in all")
    from .report.demo_page import write as write_page

    pages = write_page(out, log, {"batch": "batch", "compare": "compare", "diagnose": "diagnose",
                                  "campaign": "campaign"},
                       {"simulate": s, "summarise": inf, "batch": bres, "replay": eres, "compare": cres, "diagnose": dres,
                        "campaign": kres, "live": lres})
    if echo is not None:
        echo(f"open {pages['index']} first: every number above with what it means, and the figures "
             f"(also {pages['summary']})")
    return {"simulation": s, "info": inf, "summary": summ, "batch": bres, "replay": eres, "compare": cres,
            "diagnose": dres, "campaign": kres, "live": lres, "output_dir": str(out), "pages": pages}


def _demo_step(label: str, say: Callable[[str], None], step: Callable[[], dict],
               ticker: Callable[[str], None] | None = None, tick_s: float = 20.0) -> dict:
    """One step of the demo: its result, or {"error"} with the reason said (a short --hours can
    leave a step without data, e.g. no near-steady interval for the batch). With `ticker` (a first
    run, numba compiling), the step's elapsed time is told every tick_s so that it is never silent."""
    import threading
    import time

    t0 = time.perf_counter()
    done = threading.Event()

    def tick() -> None:
        while not done.wait(tick_s):
            ticker(f"{label}: {time.perf_counter() - t0:.0f} s so far (a first run: kernels compile as they are first needed)")

    if ticker is not None:
        threading.Thread(target=tick, daemon=True).start()
    try:
        res = step()
    except (ValueError, FloatingPointError) as exc:
        say(f"      {label}: {exc}")
        res = {"error": str(exc)}
    finally:
        done.set()
    say(f"      ({label}: {time.perf_counter() - t0:.0f} s)")
    return res


DEMO_IMPAIR = "loss=0.05,dup=0.01,reorder=0.02,corrupt=0.01,truncate=0.005"


DEMO_CAMPAIGN_SEEDS = 4
DEMO_CAMPAIGN = """# streamest demo's campaign: the EKF over {seeds} seeds of 15 min of the steady scenario,
# scored against the simulation truth (NEES, NIS, normalised errors).
[campaign]
name = "demo-consistency"
run = "replay"
scenarios = ["steady"]
hours = 0.25
seeds = {seeds}
"""


def __getattr__(name: str):
    """SimulationResult, imported with the simulator on first use."""
    if name == "SimulationResult":
        from .sim.simulator import SimulationResult

        return SimulationResult
    raise AttributeError(f"module 'streamest.api' has no attribute {name!r}")


# SimulationResult comes from __getattr__ (imported with the simulator on first use).
__all__ = ["simulate", "info", "list_effects", "scenarios", "summarise_recording", "batch", "import_csv",  # noqa: F822
           "tumbling_report", "replay", "compare", "diagnose", "trace_pass", "campaign", "demo", "play", "monitor",
           "open_recording", "Recording", "SimulationResult"]
