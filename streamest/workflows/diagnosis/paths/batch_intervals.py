"""Evidence path "batch-intervals": the registry's effects and the leads on the batch intervals' joint Eq. 20 fit.

The closed loop on the batch path: find the residual, trace it to an effect, add it, repeat.
Each round fits the joint Eq. 20 model (interval_method.global_fit) once more per candidate with
the candidate's regressor added (one coefficient per accelerometer) and tests the drop of the
residual sum of squares with an F-test; the threshold is Bonferroni-corrected over the
candidates tried (alpha / K), so that K candidates on clean data raise a false alarm with
probability alpha at most. The best significant candidate must then replicate out of sample: fit
separately on the even and on the odd intervals, its strongest sensors' coefficients keep their
sign and stay beyond 2 standard errors in both halves. It is added, and the next round starts from
the augmented model, until nothing passes. The sensors named are those whose coefficient is
beyond the Bonferroni-corrected t over candidates and sensors and, for a registry effect, within
PLAUSIBLE times its realistic magnitude (a larger one is a discrepancy the regressor only
resembles: on clean simulated data a_p^2 is significant for every sensor with K2 of -0.5 to -56
per m/s^2, against the registry's 5e-4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ....config.body import Body
from ....effects import REGISTRY
from ....interval_method import global_fit
from ....interval_method.calibrate import calibrate
from ....interval_method.database import IntervalData
from ....interval_method.effect_regressors import fit_carried
from .. import dictionary
from ..evidence import ALPHA, HALF_T, PLAUSIBLE, Evidence, PassContext

MAX_ROUNDS = 4
LOOP_STEP_TOL = 0.02  # a candidate fit, started from the current one, stops within 2 % of its sigmas (about 1 % left)


@dataclass
class Finding:
    """One effect found and added."""

    candidate: str
    effect: str | None
    regressor: str
    sensors: list[str]
    coefficient: dict  # sensor -> {value, sigma, t}
    F: float
    p_value: float
    threshold_p: float
    halves_t: dict  # "even"/"odd" -> t of the strongest sensor
    rss_drop_fraction: float


@dataclass
class LoopResult:
    """Before, after and what was found."""

    found: list[Finding]
    tried: list[dict] = field(default_factory=list)  # per round, per candidate: F, p
    before: global_fit.GlobalFit | None = None
    after: global_fit.GlobalFit | None = None
    intervals: int = 0
    pool: dict = field(default_factory=dict)  # candidate name -> dictionary.Candidate (regressors over the intervals)
    interval_times_s: list = field(default_factory=list)
    intervals_used: list = field(default_factory=list)  # (IntervalData, Eq. 18 solution) of the fits

    def refit(self, body: Body, effects: list[str]) -> tuple[global_fit.GlobalFit, dict[str, str]]:
        """The joint fit over this loop's intervals with the registry effects it can carry (and no
        others), and why it leaves out the rest (effect_regressors.fit_carried)."""
        return fit_carried(effects, [c[0] for c in self.intervals_used], [c[1] for c in self.intervals_used], body,
                           self.before)


def rss(f: global_fit.GlobalFit) -> tuple[float, int, int]:
    """(residual sum of squares, data, rank) of a joint fit."""
    n = f.intervals * len(f.residual_std_per_accel_m_s2)
    return f.residual_std_m_s2 ** 2 * max(n - f.rank, 1), n, f.rank


def _coefficient(f: global_fit.GlobalFit, name: str) -> tuple[np.ndarray, np.ndarray]:
    """A candidate's coefficients and standard errors in a fit (per accelerometer or gyro axis)."""
    if name in f.gyro_keys:
        j = f.gyro_keys.index(name)
        return f.gyro_coefficients[j], f.gyro_stderr[j]
    j = list(f.keys).index(name)
    return f.coefficients[:, j], f.stderr[:, j]


def _fit(ivs, body, extra: dict, extra_gyro: dict, init: global_fit.GlobalFit | None = None) -> global_fit.GlobalFit:
    """A candidate's joint fit, from the current one (init) and to LOOP_STEP_TOL of its standard errors."""
    return global_fit.fit(ivs, body, extra=extra or None, extra_gyro=extra_gyro or None, init=init,
                          step_tol=LOOP_STEP_TOL if init is not None else global_fit.STEP_TOL)


def _halves(db, body, extra, extra_gyro, name, init: global_fit.GlobalFit | None = None) -> dict:
    out = {}
    for key, sl in (("even", slice(0, None, 2)), ("odd", slice(1, None, 2))):
        try:
            f = _fit(db[sl], body, {k: v[sl] for k, v in extra.items()}, {k: v[sl] for k, v in extra_gyro.items()},
                     init)
        except ValueError:
            return {}
        out[key] = _coefficient(f, name)
    return out


def run(db: list[IntervalData], body: Body, alpha: float = ALPHA, max_rounds: int = MAX_ROUNDS) -> LoopResult:
    """The loop over the iterated intervals of a batch calibration."""
    cal = calibrate(db, body)
    chosen = [(iv, s) for iv, s in zip(db, cal.solutions) if s.iterated and np.all(np.isfinite(iv.temperature_degC))]
    # The batch calibration's own acceptance of Eq. 20 is not needed: a strong undeclared effect is
    # exactly what can make it refuse its corrections; the joint fit below is the loop's model.
    if len(chosen) < 6:
        raise ValueError(f"diagnosis needs at least 6 intervals where Eq. 18 converged; got {len(chosen)}")
    ivs = [c[0] for c in chosen]
    sols = [c[1] for c in chosen]
    current = global_fit.fit(ivs, body)
    pool = dictionary.batch_candidates(ivs, sols, body, current)
    res = LoopResult([], [], current, current, len(ivs), pool, [0.5 * (iv.t0_s + iv.t1_s) for iv in ivs],
                     list(zip(ivs, sols)))
    extra: dict[str, np.ndarray] = {}
    extra_gyro: dict[str, np.ndarray] = {}
    M = body.n_accel
    for _round in range(max_rounds):
        left = {k: c for k, c in pool.items() if k not in extra and k not in extra_gyro}
        if not left:
            break
        thr = alpha / len(pool)
        rss0, n, r0 = rss(current)
        tried = {}
        best = {}
        for k, c in left.items():
            try:
                f = (_fit(ivs, body, {**extra, k: c.values}, extra_gyro, current) if c.kind == "accel"
                     else _fit(ivs, body, extra, {**extra_gyro, k: c.values}, current))
            except ValueError:
                continue
            rss1, _, r1 = rss(f)
            q = max(r1 - r0, 1)
            F = ((rss0 - rss1) / q) / (rss1 / max(n - r1, 1))
            p = float(stats.f.sf(F, q, max(n - r1, 1))) if F > 0 else 1.0
            tried[k] = {"F": float(F), "p": p, "dof": [q, n - r1]}
            # F < 0: the augmented fit ended above the current one (it did not converge there).
            if F > 0 and p < thr:
                best[k] = (F, p, f, rss1)
        res.tried.append(tried)
        chosen_one = None
        for k, (F, p, f, rss1) in sorted(best.items(), key=lambda kv: -kv[1][0]):
            names = body.accel_names if pool[k].kind == "accel" else tuple(body.gyro.names)
            coef, se = _coefficient(f, k)
            t = coef / np.where(se > 0, se, np.inf)
            t_crit = stats.t.isf(alpha / (2 * len(pool) * M), max(n - f.rank, 1))
            named = [m for m in range(len(names)) if abs(t[m]) > t_crit]
            # A registry effect has a realistic magnitude: a coefficient 100 times beyond it is a
            # discrepancy that this regressor only resembles, not this effect.
            limit = PLAUSIBLE * abs(REGISTRY[pool[k].effect].default) if pool[k].effect in REGISTRY else np.inf
            implausible = [names[m] for m in named if abs(coef[m]) > limit]
            named = [m for m in named if abs(coef[m]) <= limit]
            if implausible:
                tried[k]["implausible_sensors"] = implausible
            if not named:
                continue
            ex, eg = ({**extra, k: pool[k].values}, extra_gyro) if pool[k].kind == "accel" else \
                (extra, {**extra_gyro, k: pool[k].values})
            halves = _halves(ivs, body, ex, eg, k, current)
            strongest = max(named, key=lambda m: abs(t[m]))
            ok = bool(halves) and all(
                np.sign(halves[h][0][strongest]) == np.sign(coef[strongest])
                and abs(halves[h][0][strongest]) > HALF_T * halves[h][1][strongest] for h in halves)
            tried[k]["replicated"] = ok
            if ok:
                chosen_one = (k, F, p, f, rss1, coef, se, t, named, halves, strongest, names)
                break
        if chosen_one is None:
            break
        k, F, p, f, rss1, coef, se, t, named, halves, strongest, names = chosen_one
        (extra if pool[k].kind == "accel" else extra_gyro)[k] = pool[k].values
        res.found.append(Finding(k, pool[k].effect, pool[k].regressor, [names[m] for m in named],
                                 {names[m]: {"value": float(coef[m]), "sigma": float(se[m]), "t": float(t[m])}
                                  for m in range(len(names))},
                                 float(F), p, thr,
                                 {h: float(halves[h][0][strongest] / halves[h][1][strongest]) for h in halves},
                                 float(1 - rss1 / rss0)))
        current = f
    res.after = current
    return res


class BatchIntervalsPath:
    """The registry's effects and the leads, one coefficient per sensor, in the joint Eq. 20 fit."""

    name, stage = "batch", "registry"

    def applies(self, p: PassContext) -> bool:
        """Wherever the pass has batch intervals."""
        return p.has_intervals

    def gather(self, p: PassContext, model=None) -> Evidence:
        """The loop over the intervals (LoopResult)."""
        p.say(f"{len(p.batch[1])} intervals; the loop on the batch residuals")
        return Evidence(self.name, self.stage, run(p.batch[1], p.batch[2], p.alpha))
