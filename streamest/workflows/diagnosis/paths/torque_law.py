"""Evidence path "batch-torque": the torque about the spin axis per interval against the torque law.

The closed loop on the torque: the torque about the spin axis per interval, tested against the
torque law the model has, for a law it lacks (a leak torque growing with time, one varying with
the spin or the temperature).

Neither estimator's accelerometer or gyro residual shows such an effect: the batch path frees the
torque per interval, the EKF carries it as a random walk, and both follow it. What shows it is the
torques they estimate. Per interval, tau_j = s^T J Omega'_mean about the spin axis s
(interval_method/spin_torque.py, with the rate fit's standard error), fitted by weighted least
squares to the base law (a constant and the leak's torque per bar of HPT), and each candidate
regressor added in turn:

    F = (RSS_0 - RSS_1) / (RSS_1 / dof_1)   on (1, dof_1)

Bonferroni over the candidates (alpha / K); the best significant one must replicate out of
sample, on the even and on the odd intervals alone (its coefficient's sign kept and beyond
loop.HALF_T standard errors in both), is added, and the next round starts, until nothing passes.
The candidates are the dictionary's torque entries (dictionary.torque_candidates): the registry's
torque effects with the registry's regressor about the spin axis, the leads (spin, HPT squared,
time since a firing: indications) and the traced signals about the spin axis.

Candidates can be confounded: on a pass where HPT falls linearly after the opening, HPT^2 and the
time since the opening fit equally well (F 1788 and 1792 on one seed). The leader is tested given
each of the next two; where it is not significant given a rival, the data cannot tell them apart,
and a registry effect among them (which the estimators can add) is taken, with the others named
in `confounded_with`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats
from scipy.optimize import brentq

from ....config.body import Body
from ....interval_method.database import IntervalData, PassData
from ....interval_method.spin_torque import (SpinTorques, TorqueLaw, base_columns, fit_law, leak_onset,
                                            spin_torques)
from .... import effects as fx
from .. import dictionary
from ..dictionary import Candidate
from ....spec.model_file import load_model
from ..evidence import ALPHA, HALF_T, PLAUSIBLE, Evidence, PassContext

MAX_ROUNDS = 3
JOINT_MAX = 3  # the leader and up to two rivals, tested given each other
SENSOR = "torque"  # what a torque finding names in place of a sensor


@dataclass
class TorqueResult:
    """The torque loop: before and after, what was found, every round's tests."""

    before: TorqueLaw
    after: TorqueLaw
    found: list[dict] = field(default_factory=list)
    tried: list[dict] = field(default_factory=list)
    intervals: int = 0
    leak_onset_s: float = np.inf
    pool: dict = field(default_factory=dict)  # candidate name -> dictionary.Candidate (regressors over the intervals)


def _test(st: SpinTorques, cols: dict, cand: Candidate, current: TorqueLaw) -> tuple[float, float, TorqueLaw]:
    f = fit_law(st, {**cols, cand.name: cand.values})
    if f.dof >= current.dof:  # collinear with the law already there
        return 0.0, 1.0, f
    F = (current.rss - f.rss) / (f.rss / max(f.dof, 1))
    return float(F), float(stats.f.sf(F, current.dof - f.dof, max(f.dof, 1))) if F > 0 else 1.0, f


def _halves(st: SpinTorques, cols: dict, cand: Candidate) -> dict[str, tuple[float, float]]:
    out = {}
    n = len(st.torque_N_m)
    for key, rows in (("even", np.arange(0, n, 2)), ("odd", np.arange(1, n, 2))):
        f = fit_law(st, {**cols, cand.name: cand.values}, rows)
        if f.dof < 1:
            return {}
        out[key] = (float(f.coefficients[-1]), float(f.stderr[-1]))
    return out


def run(passes: list[PassData], db: list[IntervalData], body: Body, alpha: float = ALPHA,
        declared: tuple[str, ...] = ()) -> TorqueResult:
    """The loop over the intervals' spin-axis torques; `declared`: torque effects the model already has."""
    st = spin_torques(db, body.preflight_inertia_kg_m2, body.sample_rate_hz)
    t_on = leak_onset(passes, db)
    pool = dictionary.torque_candidates(db, st, t_on, body)
    cols = base_columns(db)
    for name in declared:
        if name in pool:
            cols[name] = pool.pop(name).values
    current = fit_law(st, cols)
    res = TorqueResult(current, current, intervals=len(db), leak_onset_s=t_on, pool=pool)
    for _round in range(MAX_ROUNDS):
        left = {k: c for k, c in pool.items() if k not in cols}
        if not left:
            break
        thr = alpha / len(pool)
        tried, best = {}, []
        for k, c in left.items():
            F, p, f = _test(st, cols, c, current)
            tried[k] = {"F": F, "p": p, "coefficient": float(f.coefficients[-1]), "sigma": float(f.stderr[-1])}
            if p < thr:
                best.append((F, k, f))
        res.tried.append(tried)
        chosen = None
        best = _untie(st, cols, sorted(best, reverse=True), pool, current, thr, tried)
        for F, k, f in best:
            c = pool[k]
            value, sigma = float(f.coefficients[-1]), float(f.stderr[-1])
            if c.effect in fx.REGISTRY and abs(value) > PLAUSIBLE * abs(fx.get(c.effect).default):
                tried[k]["implausible"] = True
                continue
            halves = _halves(st, cols, c)
            ok = bool(halves) and all(np.sign(v) == np.sign(value) and abs(v) > HALF_T * s for v, s in halves.values())
            tried[k]["replicated"] = ok
            if ok:
                chosen = (k, F, tried[k]["p"], f, value, sigma, halves)
                break
        if chosen is None:
            break
        k, F, p, f, value, sigma, halves = chosen
        c = pool[k]
        res.found.append({
            "candidate": k, "effect": c.effect or f"unregistered:{k}", "sensor": SENSOR, "sensors": [SENSOR],
            "regressor": c.regressor,
            "coefficient": {SENSOR: {"value": value, "sigma": sigma, "t": value / sigma}},
            "unit": (fx.get(c.effect).unit if c.effect else f"N m per unit of {c.regressor}"),
            "F": F, "p_value": p, "threshold_p": thr, "halves_t": {h: v / s for h, (v, s) in halves.items()},
            "rss_drop_fraction": float(1 - f.rss / current.rss),
            "evidence": (f"spin-axis torque per interval ({len(db)} intervals): F = {F:.1f}, p = {p:.1e} < {thr:.1e} "
                         f"(alpha / candidates); torque residual rms {current.residual_rms_N_m:.2e} -> "
                         f"{f.residual_rms_N_m:.2e} N m; replicated on even and odd intervals (t "
                         + ", ".join(f"{h} {v / s:+.1f}" for h, (v, s) in halves.items()) + ")"),
        })
        if tried[k].get("confounded_with"):
            res.found[-1]["confounded_with"] = tried[k]["confounded_with"]
            res.found[-1]["evidence"] += ("; the data cannot tell it from " + ", ".join(tried[k]["confounded_with"])
                                          + " (neither significant given the other): the registry effect is taken")
        cols[k] = c.values
        current = f
    res.after = current
    return res


def _untie(st: SpinTorques, cols: dict, ranked: list, pool: dict, current: TorqueLaw, thr: float,
           tried: dict) -> list:
    """The ranking with the leader's confounded rivals resolved: a rival is confounded when the
    leader is not significant given it (the joint fit's F for dropping the leader). Among the
    leader and its confounded rivals a registry effect (which the estimators can add) goes first;
    the others are named beside it (confounded_with)."""
    if len(ranked) < 2:
        return ranked
    lead = ranked[0][1]
    tied = []
    for _F, k, _f in ranked[1:JOINT_MAX]:
        both = fit_law(st, {**cols, lead: pool[lead].values, k: pool[k].values})
        without_lead = fit_law(st, {**cols, k: pool[k].values})
        F = (without_lead.rss - both.rss) / (both.rss / max(both.dof, 1))
        if not (F > 0 and stats.f.sf(F, 1, max(both.dof, 1)) < thr):
            tied.append(k)
    if not tied:
        return ranked
    group = [lead, *tied]
    first = next((k for k in group if pool[k].effect is not None), lead)
    tried[first]["confounded_with"] = [k for k in group if k != first]
    return sorted(ranked, key=lambda r: r[1] != first)


def detection_limits(res: TorqueResult, alpha: float = ALPHA, power: float = 0.9) -> dict[str, float]:
    """Per registry torque effect tested in the first round: the coefficient found `power` of the
    time, from its first-round standard error sigma. Found means beyond the Bonferroni z on the
    whole pass and beyond HALF_T on each half (sigma sqrt 2 there), taken as independent:
    Phi(z - z_thr) Phi(z / sqrt 2 - HALF_T)^2 = power, solved for z; the limit is z sigma."""
    first = res.tried[0] if res.tried else {}
    z_thr = stats.norm.isf(alpha / max(len(first), 1) / 2)

    def miss(z: float) -> float:
        return stats.norm.cdf(z - z_thr) * stats.norm.cdf(z / np.sqrt(2.0) - HALF_T) ** 2 - power

    z = brentq(miss, 0.0, z_thr + 20.0)
    return {k: float(z * v["sigma"]) for k, v in first.items() if "sigma" in v and k in fx.REGISTRY}


class TorqueLawPath:
    """The spin-axis torque per interval against the law the model has (its known torques declared)."""

    name, stage = "batch-torque", "registry"

    def applies(self, p: PassContext) -> bool:
        """Wherever the pass has batch intervals."""
        return p.has_intervals

    def gather(self, p: PassContext, model=None) -> Evidence:
        """The loop over the torques (TorqueResult); the model's known and estimated torques are part of the law."""
        p.say("the loop on the torque about the spin axis")
        passes, db, body = p.batch
        fm = load_model(body, model)
        declared = tuple(n for n, _v in fm.known_torque) + fm.layout.torque_terms
        return Evidence(self.name, self.stage, run(passes, db, body, p.alpha, declared))
