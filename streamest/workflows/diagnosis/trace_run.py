"""trace_pass(): the residual tracer on one pass, its findings turned into model terms and verified.

Three residuals, each against the dictionary of effects/traced.py (tracer.py says how a signal is
selected): the batch intervals' (slow effects, which the EKF's random walks partly follow), the
spin-axis torque per interval (torque_path.py, the dictionary among its candidates) and the EKF's
innovations (fast ones: once per revolution, the dips; and the gyros). What is found becomes a
term of the model file (a traced term: coefficient x the named signal, carried by the EKF and the
batch path like any effect). The EKF is run with the new model file and, while it fits worse
than the one before (ekf_only.worse: it diverges, raises the mean NIS or the innovations), the
weakest addition is dropped and reported under `refused`.

Then the random walks: a channel whose innovations, with the terms, still wander on each half
of the pass (tracer.walk_evidence) gets a proposal of process noise on that sensor's bias, one
channel at a time, the clearest first. It is kept if the EKF fits no worse and the channel's
600 s misfit shrinks by RW_GAIN; a traced term on the same channel is then dropped if the walk
alone fits as well (a slow signal fitted to a walk: the batch intervals see a walk as a slow
wander that a housekeeping lag or the time can follow for one pass).

What stays significant with the final model is reported under `unexplained`, with its
signature: the EKF's channels, the torque law and the batch intervals' residuals
(tracer.interval_misfit).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import stats

from ... import effects as fx
from ...config.body import Body
from ...ekf.output import summary
from ...ekf.replay import replay
from ...interval_method import global_fit
from ...interval_method.calibrate import calibrate
from ...interval_method.run import database
from ...interval_method.spin_torque import law_summary
from ...spec.model_file import load_model
from ...telemetry.mcap_io import Recording
from . import torque_path, tracer
from .loop import ALPHA
from .model_file import write_model

PRIOR_FACTOR = 10.0  # a traced term's prior sigma: this many times the coefficient the tracer found
MAX_RETRIES = 3  # model files tried after the first, each with its weakest addition dropped
# Worse means worse beyond chance: the mean NIS of ~6e5 updates has a standard error of ~2e-3, and
# a slow effect's term changes the innovations' rms by parts in 1e4 either way.
NIS_TOL = 6e-3
RMS_TOL = 1e-3
MAX_WALKS = 3  # random-walk proposals tried, one at a time
RW_GAIN = 0.3  # a random-walk proposal is kept where its channel's 600 s chi2 per dof drops by this fraction


def _slow(m: dict) -> float:
    """A misfit's chi2 per dof of its longest windows (the slow wander)."""
    w = m.get("windows", {})
    return float(w[max(w, key=lambda k: float(k[:-1]))]["chi2_per_dof"]) if w else np.nan


def _ekf(path: str, model) -> tuple[object, dict]:
    """(the EKF run, its summary for before/after) with a model file; (None, {"diverged": why}) if it diverges."""
    try:
        run = replay(path, model)
    except FloatingPointError as exc:
        return None, {"diverged": str(exc)}
    s = summary(run, Recording(path))
    return run, {"nis": s["nis"], "innovation_rms": s["innovation_rms"], "final": s["final"],
                 **({"truth_check": s["truth_check"]} if "truth_check" in s else {})}


def _flat(final: dict) -> dict[str, tuple[float, float]]:
    """state element -> (value, sigma) from a summary's final estimates."""
    out = {}
    for block, d in final.items():
        if isinstance(d, dict) and "value" in d and "sigma" in d:
            v, s = np.atleast_1d(d["value"]), np.atleast_1d(d["sigma"])
            for i in range(len(v)):
                out[f"{block}[{i}]" if len(v) > 1 else block] = (float(v[i]), float(s[i]))
        elif isinstance(d, dict):
            for k, e in d.items():
                if isinstance(e, dict) and "value" in e and "sigma" in e and np.isscalar(e["value"]):
                    out[f"{block}.{k}"] = (float(e["value"]), float(e["sigma"]))
    return out


def moved(before: dict, after: dict, threshold_sigma: float = 1.0) -> dict:
    """The estimates that moved by more than threshold_sigma of their sigma after, between two summaries."""
    b, a = _flat(before.get("final", {})), _flat(after.get("final", {}))
    out = {}
    for k in sorted(set(a) & set(b)):
        vb, (va, sa) = b[k][0], a[k]
        if sa > 0 and abs(va - vb) > threshold_sigma * sa:
            out[k] = {"before": vb, "after": va, "sigma_after": sa, "shift_sigma": (va - vb) / sa}
    return out


def torque_unexplained(tr: torque_path.TorqueResult) -> dict | None:
    """The spin-axis torque's misfit after the torque loop, with its signature, if p < tracer.MISFIT_P."""
    law = tr.after
    s = law_summary(law)
    dof = max(int(law.dof), 1)
    p = float(stats.chi2.sf(s["chi2_per_dof"] * dof, dof))
    if p >= tracer.MISFIT_P:
        return None
    r = np.asarray(law.residual_N_m, float)
    i = int(np.argmax(np.abs(r)))
    quarters = [float(np.sum(q ** 2)) for q in np.array_split(r, 4)]
    return {"channel": "torque", "target": "torque",
            "misfit": {"chi2_per_dof": s["chi2_per_dof"], "dof": dof, "p": p},
            "signature": {"largest_interval": i, "largest_residual_N_m": float(r[i]), "intervals": len(r),
                          "quarters_share": (np.array(quarters) / max(sum(quarters), 1e-300)).round(3).tolist(),
                          "lag1_autocorrelation": float(np.corrcoef(r[:-1], r[1:])[0, 1]) if len(r) > 2 else None}}


def _batch_inputs(path: str, body: Body | None, say) -> tuple:
    """(passes, intervals, body, iterated intervals, their Eq. 18 solutions, the joint Eq. 20 fit)."""
    passes, db, body = database([path], body, say)
    cal = calibrate(db, body)
    chosen = [(iv, s) for iv, s in zip(db, cal.solutions) if s.iterated and np.all(np.isfinite(iv.temperature_degC))]
    ivs, sols = [c[0] for c in chosen], [c[1] for c in chosen]
    return passes, db, body, ivs, sols, global_fit.fit(ivs, body)


def trace_pass(path: str | Path, model: str | Path | None = None, body: Body | None = None, alpha: float = ALPHA,
               progress: Callable[[str], None] | None = None, batch: tuple | None = None,
               torque: torque_path.TorqueResult | None = None, out_model: Path | None = None) -> dict:
    """The tracer on one pass with a model file (None: the built-in): what it finds, the model file with
    it (out_model, else a temporary one), before and after, what it refused, what stays unexplained.

    batch: (passes, intervals, body, iterated intervals, solutions, joint fit) from a diagnosis that
    has them; torque: its torque loop (whose candidates include the dictionary)."""
    say = progress or (lambda _s: None)
    t0 = time.perf_counter()
    path = str(path)
    if batch is None:
        batch = _batch_inputs(path, body, say)
    passes, db, body, ivs, sols, fit = batch
    fm = load_model(body, model)
    say("tracer: the batch intervals' residuals against the signals")
    ti = tracer.trace_intervals(ivs, sols, fit, body, alpha, model_terms=fm.layout.accel_terms + fm.layout.state_terms)
    if torque is None:
        torque = torque_path.run(passes, db, body, alpha, tuple(n for n, _v in fm.known_torque) + fm.layout.torque_terms)
    say("tracer: the EKF's innovations against the signals")
    run0, est0 = _ekf(path, model)
    if run0 is None:
        return {"diverged": est0["diverged"], "found": [], "unexplained": [
            {"channel": "all", "signature": f"the filter diverges with the base model: {est0['diverged']}"}]}
    te = tracer.trace(run0, Recording(path), alpha)
    found = ti.found + te.found
    found += [{"channel": "torque", "target": "torque", "signal": f["effect"][len(fx.traced.name("torque", "")):],
               "term": f["effect"], "coefficient": f["coefficient"]["torque"]["value"],
               "sigma": f["coefficient"]["torque"]["sigma"], "unit": fx.get(f["effect"]).unit,
               "meaning": fx.traced.parse(f["effect"])[1].meaning, "family": fx.traced.parse(f["effect"])[1].family,
               "operator": fx.traced.parse(f["effect"])[1].operator, "lag_s": fx.traced.parse(f["effect"])[1].lag_s,
               "p": f["p_value"], "threshold_p": f["threshold_p"], "halves_z": f["halves_t"], "path": "batch-torque",
               "z": f["coefficient"]["torque"]["t"],
               "reading": f"the torque about the spin axis follows {fx.traced.parse(f['effect'])[1].meaning}"}
              for f in torque.found if fx.traced.is_traced(f["effect"])]
    # One term per signal: the strongest finding carries it (all sensors' coefficients are estimated).
    terms: dict[str, dict] = {}
    not_carried = []
    for f in sorted(found, key=lambda f: -abs(f["z"])):
        if f["target"] == "gyro":
            not_carried.append({**f, "why": "the EKF has no telemetry gyro terms: reported, not added"})
            continue
        terms.setdefault(f["term"], f)
    L = fm.layout
    from .ekf_only import worse

    refused = []
    tmp = tempfile.TemporaryDirectory()
    target = out_model if out_model is not None else Path(tmp.name) / "model.toml"
    est, run, used = est0, run0, []
    # The terms first, the weakest dropped while the model file fits worse.
    cand = sorted(terms.values(), key=lambda a: -abs(a["z"]))
    tries = 0
    while cand and tries <= MAX_RETRIES:
        tries += 1
        say(f"tracer: the EKF with {len(cand)} traced term(s)")
        run1, est1 = _ekf(path, _write(model, cand, target, L, body))
        why = worse(est1, est0, NIS_TOL, RMS_TOL)
        if not why:
            est, run, used = est1, run1, list(cand)
            break
        refused.append({**_brief(cand[-1]), "why": f"the model file fits worse with it: {why}"})
        cand.pop()
    refused += [{**_brief(a), "why": "not tried: the retries ran out"} for a in (cand if not used else [])]
    # Then the random walks, from what stays after the terms, one at a time, the clearest first (a
    # walk on one sensor moves the c.m. and so the others' residuals): each kept only where its
    # channel's slow wander shrinks; then a term on the walk's channel is kept only if the walk
    # alone fits worse.
    current = te if run is run0 else tracer.trace(run, Recording(path), alpha, max_terms=0)
    proposals, tried_walk = [], set()
    for _round in range(MAX_WALKS):
        fresh = [p for p in _walk_proposals(current, body) if p["channel"] not in tried_walk]
        if not fresh:
            break
        p = min(fresh, key=lambda p: max(p["halves_p"]))
        tried_walk.add(p["channel"])
        proposals.append(p)
        say(f"tracer: the EKF with a random walk on {p['channel']}")
        run2, est2 = _ekf(path, _write(model, used + [p], target, L, body))
        why = worse(est2, est, NIS_TOL, RMS_TOL)
        if why:
            refused.append({**_brief(p), "why": f"the model file fits worse with it: {why}"})
            continue
        tr2 = tracer.trace(run2, Recording(path), alpha, max_terms=0)
        b_slow = _slow(next(c.misfit_after for c in current.channels if c.channel == p["channel"]))
        a_slow = _slow(next(c.misfit_after for c in tr2.channels if c.channel == p["channel"]))
        if not a_slow <= (1 - RW_GAIN) * b_slow:
            refused.append({**_brief(p), "why": f"its channel's slow wander did not shrink by {RW_GAIN:.0%} "
                                                f"(600 s chi2/dof {b_slow:.2f} -> {a_slow:.2f})"})
            continue
        est, run, used, current = est2, run2, used + [p], tr2
        shadowed = [a for a in used if "term" in a and a["channel"] == p["channel"]]
        if shadowed:
            say(f"tracer: the EKF with the random walk on {p['channel']} alone, without its {len(shadowed)} term(s)")
            rest = [a for a in used if a not in shadowed]
            run3, est3 = _ekf(path, _write(model, rest, target, L, body))
            if not worse(est3, est, NIS_TOL, RMS_TOL):
                refused += [{**_brief(a), "why": f"a random walk on {a['channel']} fits as well without it: "
                                                 "the term had followed the walk"} for a in shadowed]
                est, run, used = est3, run3, rest
                current = tracer.trace(run, Recording(path), alpha, max_terms=0)
    _write(model, used, target, L, body)
    unexplained = [{**u, "path": "ekf-innovations"} for u in current.unexplained]
    unexplained += _batch_unexplained(ti, used)
    tu = torque_unexplained(torque)
    if tu is not None and not any(f["channel"] == "torque" for f in used):
        unexplained.append(tu)
    for u in unexplained:
        u.setdefault("why", "significant misfit that no signal of the dictionary explains")
    out = {
        "found": [{**f, "added": any(a is f for a in used)} for f in terms.values()],
        "not_carried": not_carried,
        "proposals": [{**p, "accepted": any(a is p for a in used)} for p in proposals],
        "refused": refused,
        "unexplained": unexplained,
        "candidates": {"accel_innovations": te.candidates, "batch_intervals": ti.candidates,
                       "torque": len(torque.pool)},
        "threshold_p": {"innovations": te.threshold_p, "intervals": ti.threshold_p},
        "channels": {c.channel: {"rms_before": c.rms_before, "rms_after": c.rms_after, "misfit": c.misfit_after,
                                 "tried": c.tried[:1]} for c in te.channels},
        "before": {k: est0[k] for k in ("nis", "innovation_rms")},
        "after": {k: est[k] for k in ("nis", "innovation_rms")} if "nis" in est else est,
        "estimates_moved": moved(est0, est) if used else {},
        "model_file": str(target) if out_model is not None else None,
        "model_added": [_brief(a)["term"] for a in used],
    }
    out["ekf_summaries"] = {"before": _summary_of(est0, model), "after": _summary_of(est, target if used else model)}
    if "truth_check" in est0:
        out["truth_check_max_abs_z"] = {k: {"before": max(abs(z) for z in est0["truth_check"][k]["z"]),
                                            "after": max(abs(z) for z in est["truth_check"][k]["z"])
                                            if k in est.get("truth_check", {}) else None}
                                        for k in est0["truth_check"]}
    out["seconds"] = time.perf_counter() - t0
    tmp.cleanup()
    return out


def _batch_unexplained(ti: tracer.TraceResult, used: list[dict]) -> list[dict]:
    """The sensors whose interval residuals stay serially correlated (tracer.interval_misfit) with what was
    added: after the interval findings where all of them were added, else before them."""
    added = {a["term"] for a in used if "term" in a}
    out = []
    M = sum(c.target == "accel" for c in ti.channels)
    for c in ti.channels:
        if c.target != "accel" or not c.misfit_after:
            continue
        m = c.misfit_after if all(f["term"] in added for f in c.found) else c.misfit_before
        if m["p"] < tracer.MISFIT_P / M:
            out.append({"channel": c.channel, "target": "accel", "path": "batch-intervals", "misfit": m,
                        "signature": {k: v for k, v in m.items() if k != "p"}})
            if any("block" in a and a["channel"] == c.channel for a in used):
                out[-1]["why"] = (f"the interval fit holds each bias constant: the random walk on {c.channel} "
                                  "that the EKF now carries is not a term the batch path can take")
    return out


def _walk_proposals(tr: tracer.TraceResult, body: Body) -> list[dict]:
    """Process noise on a sensor's bias wherever the residual wanders like a random walk (tracer.walk_evidence)."""
    out = []
    for c in tr.channels:
        q = (c.signature or {}).get("random_walk_density_per_sqrt_s")
        if q is None:
            continue
        block = "accel_bias_m_s2" if c.target == "accel" else "gyro_bias_rad_s"
        names = list(body.accel_names) if c.target == "accel" else list(body.gyro.names)
        hp = c.signature["random_walk"]["halves_p"]
        out.append({"channel": c.channel, "block": block, "element": names.index(c.channel), "density_per_sqrt_s": q,
                    "allan_slope": c.signature["allan"]["slope"], "halves_p": hp,
                    "why": f"the residual wanders on each half of the pass (white-noise p {hp[0]:.0e}, {hp[1]:.0e}): "
                           f"process noise on {c.channel}'s bias"})
    return out


def _summary_of(est: dict, model) -> dict:
    """A replay's NIS, innovation rms and largest |z| per state group against the truth (diagnose's `ekf` form)."""
    out = {"nis": est["nis"], "innovation_rms": est["innovation_rms"], "model": str(model) if model else "built-in"}
    if "truth_check" in est:
        out["truth_check_max_abs_z"] = {k: max(abs(z) for z in v["z"]) for k, v in est["truth_check"].items()}
    return out


def _brief(a: dict) -> dict:
    """An addition's name and channel."""
    if "block" in a:
        return {"term": f"{a['block']}.{a['channel']} random walk", "channel": a["channel"]}
    return {"term": a["term"], "channel": a["channel"]}


def _write(model, additions: list[dict], target: Path, L, body: Body) -> Path:
    """The model file with the additions: traced terms with their priors, random walks as process noise."""
    terms = [a["term"] for a in additions if "term" in a]
    priors = {a["term"]: PRIOR_FACTOR * max(abs(a["coefficient"]), a.get("sigma", 0.0) or 0.0)
              for a in additions if "term" in a}
    noise: dict[str, list[float]] = {}
    for a in additions:
        if "block" in a:
            sl = L.slices.get(a["block"])
            if sl is None:
                continue
            q = noise.setdefault(a["block"], L.process_noise_density[sl].tolist())
            q[a["element"]] = float(np.hypot(q[a["element"]], a["density_per_sqrt_s"]))
    return write_model(model, terms, target, priors, None, noise)
