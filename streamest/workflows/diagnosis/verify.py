"""What a stage's findings become in the model file, one model change at a time, never one that fits worse.

Two procedures, both judged by fit_check.worse on a replay of the pass with the new model file:

- accept_in_order (the registry stage on a pass without batch intervals): each found effect, in
  the order found, must make the model file fit no worse than the one without it (the found
  effects' priors differ from those tested, and an effect found after the rotor can spoil it while
  the whole still beats the rigid model: on a resampled throw a cross-axis tilt after the rotor
  took the mean NIS from 1.25 to 1.97). One that fits worse is dropped and reported; the next is
  tried on the model kept so far.
- add_traced (the signals stage): the traced terms first, the weakest dropped while the model file
  fits worse; then the random walks, one channel at a time, the clearest first, each kept only if
  the EKF fits no worse and the channel's 600 s misfit shrinks by RW_GAIN; a traced term on the
  same channel is then dropped if the walk alone fits as well (a slow signal fitted to a walk: the
  batch intervals see a walk as a slow wander that a housekeeping lag or the time can follow for
  one pass).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...config.body import Body
from ...telemetry.mcap_io import Recording
from .fit_check import estimates, ekf_run, worse
from .model_file import write_model
from .paths.innovations import trace
from .tracer import TraceResult

PRIOR_FACTOR = 10.0  # a traced term's prior sigma: this many times the coefficient the tracer found
MAX_RETRIES = 3  # model files tried after the first, each with its weakest addition dropped
# Worse means worse beyond chance: the mean NIS of ~6e5 updates has a standard error of ~2e-3, and
# a slow effect's term changes the innovations' rms by parts in 1e4 either way.
NIS_TOL = 6e-3
RMS_TOL = 1e-3
MAX_WALKS = 3  # random-walk proposals tried, one at a time
RW_GAIN = 0.3  # a random-walk proposal is kept where its channel's 600 s chi2 per dof drops by this fraction


def accept_in_order(path: str, model, found: list[dict], priors: dict, workdir: Path,
                    say=lambda _s: None) -> tuple[list[dict], list[dict], list[str], dict, dict]:
    """Each finding added in turn where it fits no worse: (kept findings, refused, kept effects, the EKF
    before, the EKF after)."""
    before = estimates(path, model)
    refused, kept, kept_found, after = [], [], [], before
    for d in found:
        trial = write_model(model, [*kept, d["effect"]], workdir / f"model_step{len(kept) + 1}.toml", priors)
        with_it = estimates(path, trial)
        why = worse(with_it, after)
        if why:
            say(f"EKF path: {d['effect']} dropped: with it the model file fits worse ({why})")
            refused.append({"effect": d["effect"], "reason": why, "coefficient": d["coefficient"]})
            continue
        kept.append(d["effect"])
        kept_found.append(d)
        after = with_it
    return kept_found, refused, kept, before, after


@dataclass
class Traced:
    """What add_traced kept and refused, and the EKF with the final model file."""

    used: list[dict] = field(default_factory=list)  # the traced findings and walk proposals in the model file
    refused: list[dict] = field(default_factory=list)
    proposals: list[dict] = field(default_factory=list)
    est: dict = field(default_factory=dict)  # fit_check.ekf_run's summary with the final model
    run: object = None
    current: TraceResult | None = None  # the innovations traced with the final model


def add_traced(path: str, model, body: Body, alpha: float, say, terms: list[dict], est0: dict, run0,
               te: TraceResult, target: Path, layout) -> Traced:
    """The traced terms, then the random walks, into the model file at target, each change kept only
    where the model file fits no worse (module docstring)."""
    out = Traced(est=est0, run=run0)
    # The terms first, the weakest dropped while the model file fits worse.
    cand = sorted(terms, key=lambda a: -abs(a["z"]))
    tries = 0
    while cand and tries <= MAX_RETRIES:
        tries += 1
        say(f"tracer: the EKF with {len(cand)} traced term(s)")
        run1, est1 = ekf_run(path, write_traced(model, cand, target, layout))
        why = worse(est1, est0, NIS_TOL, RMS_TOL)
        if not why:
            out.est, out.run, out.used = est1, run1, list(cand)
            break
        out.refused.append({**brief(cand[-1]), "why": f"the model file fits worse with it: {why}"})
        cand.pop()
    out.refused += [{**brief(a), "why": "not tried: the retries ran out"} for a in (cand if not out.used else [])]
    # Then the random walks, from what stays after the terms, one at a time, the clearest first (a
    # walk on one sensor moves the c.m. and so the others' residuals): each kept only where its
    # channel's slow wander shrinks; then a term on the walk's channel is kept only if the walk
    # alone fits worse.
    out.current = te if out.run is run0 else trace(out.run, Recording(path), alpha, max_terms=0)
    tried_walk = set()
    for _round in range(MAX_WALKS):
        fresh = [p for p in walk_proposals(out.current, body) if p["channel"] not in tried_walk]
        if not fresh:
            break
        p = min(fresh, key=lambda p: max(p["halves_p"]))
        tried_walk.add(p["channel"])
        out.proposals.append(p)
        say(f"tracer: the EKF with a random walk on {p['channel']}")
        run2, est2 = ekf_run(path, write_traced(model, out.used + [p], target, layout))
        why = worse(est2, out.est, NIS_TOL, RMS_TOL)
        if why:
            out.refused.append({**brief(p), "why": f"the model file fits worse with it: {why}"})
            continue
        tr2 = trace(run2, Recording(path), alpha, max_terms=0)
        b_slow = _slow(next(c.misfit_after for c in out.current.channels if c.channel == p["channel"]))
        a_slow = _slow(next(c.misfit_after for c in tr2.channels if c.channel == p["channel"]))
        if not a_slow <= (1 - RW_GAIN) * b_slow:
            out.refused.append({**brief(p), "why": f"its channel's slow wander did not shrink by {RW_GAIN:.0%} "
                                                    f"(600 s chi2/dof {b_slow:.2f} -> {a_slow:.2f})"})
            continue
        out.est, out.run, out.used, out.current = est2, run2, out.used + [p], tr2
        shadowed = [a for a in out.used if "term" in a and a["channel"] == p["channel"]]
        if shadowed:
            say(f"tracer: the EKF with the random walk on {p['channel']} alone, without its {len(shadowed)} term(s)")
            rest = [a for a in out.used if a not in shadowed]
            run3, est3 = ekf_run(path, write_traced(model, rest, target, layout))
            if not worse(est3, out.est, NIS_TOL, RMS_TOL):
                out.refused += [{**brief(a), "why": f"a random walk on {a['channel']} fits as well without it: "
                                                    "the term had followed the walk"} for a in shadowed]
                out.est, out.run, out.used = est3, run3, rest
                out.current = trace(out.run, Recording(path), alpha, max_terms=0)
    write_traced(model, out.used, target, layout)
    return out


def _slow(m: dict) -> float:
    """A misfit's chi2 per dof of its longest windows (the slow wander)."""
    w = m.get("windows", {})
    return float(w[max(w, key=lambda k: float(k[:-1]))]["chi2_per_dof"]) if w else np.nan


def walk_proposals(tr: TraceResult, body: Body) -> list[dict]:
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


def brief(a: dict) -> dict:
    """An addition's name and channel."""
    if "block" in a:
        return {"term": f"{a['block']}.{a['channel']} random walk", "channel": a["channel"]}
    return {"term": a["term"], "channel": a["channel"]}


def write_traced(model, additions: list[dict], target: Path, layout) -> Path:
    """The model file with the additions: traced terms with their priors, random walks as process noise."""
    terms = [a["term"] for a in additions if "term" in a]
    priors = {a["term"]: PRIOR_FACTOR * max(abs(a["coefficient"]), a.get("sigma", 0.0) or 0.0)
              for a in additions if "term" in a}
    noise: dict[str, list[float]] = {}
    for a in additions:
        if "block" in a:
            sl = layout.slices.get(a["block"])
            if sl is None:
                continue
            q = noise.setdefault(a["block"], layout.process_noise_density[sl].tolist())
            q[a["element"]] = float(np.hypot(q[a["element"]], a["density_per_sqrt_s"]))
    return write_model(model, terms, target, priors, None, noise)
