"""Evidence path "ekf": each candidate effect in the EKF's state, tested on its estimate.

The batch path sees interval means only; effects whose signature lives inside an interval (a
tilted axis seen through the nutation, a bias that follows the voltage's dips) or that need the
state (a_p^2, the specific force across an axis, the rate) are tested here. For each registry
effect the EKF can carry (ekf.replay.can_estimate) and the model lacks, the pass is replayed with
the effect's coefficients in the state (one per sensor, prior 10x the realistic magnitude):
because the innovations of a consistent filter are white, its final estimate c with covariance C
is the generalised least-squares fit of the effect to the innovations (with the prior), and

    chi2 = c^T C^-1 c  (k sensors, k dof)

tests "no such effect" as an F-test does on the batch residuals (conservatively: the prior's
pull makes E[chi2] <= k under no effect). Each sensor's coefficient is reported as the data's
own estimate, the prior's information taken out (without_prior), and its z = c_d / sigma_d is
exactly normal under no effect. The threshold is
Bonferroni-corrected over the candidates of the round (alpha / K); the sensors named are those
beyond the corrected z over candidates and sensors, within loop.PLAUSIBLE times the realistic
magnitude. Where several candidates pass, the strongest JOINT_MAX are replayed together and
ranked by their evidence given each other (each block's marginal of the joint posterior: a tilt,
K2 and a gyro scale all change the centripetal readings in step, and alone each borrows the
others' evidence). A finding must replicate on each half of the pass: the named sensors'
matched-filter z along the whole pass's pattern beyond HALF_Z in both halves, and each half's
multiple of the whole pass's within a factor HALF_RATIO (_replicate). Then it joins the model and
the next round starts, until nothing passes.

Each candidate's posterior sigma on the first round is also the pass's detection limit for it:
(z threshold + 1.28) sigma is the magnitude found nine times in ten.

Beside the registry's effects, each auxiliary channel of the recording (a flywheel's speed) is a
candidate internal rotor, `internal_rotor:<channel>`: its momentum per unit speed k (kg m^2,
J_r times the axis, three components in the body axes) in the state, h = k w in Euler's
equations (spec/model_file.py rotor_momentum_kg_m2), tested the same way on 3 dof.
"""

from __future__ import annotations

import multiprocessing
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import stats

from ....config.body import Body
from ....ekf.filter import counters
from ....ekf.output import mean_nis, offered_rms
from ....ekf.kernel_inputs import can_estimate
from ....ekf.replay import replay
from .... import effects as fx
from ....preprocess.free_flight import recording_window_s
from ....preprocess.lowpass import lowpass_with_rate
from ....telemetry.mcap_io import AUX_TOPIC, Recording
from ..evidence import ALPHA, PLAUSIBLE, Evidence, PassContext
from ..model_file import ROTOR, declared, rotor_channel, rotor_prior, write_model

MAX_ROUNDS = 3
HALF_Z = 1.5  # each half beyond this z: the whole-pass test (Bonferroni) already holds the false alarms
HALF_RATIO = 3.0  # each half's effect within this factor of the whole pass's
POWER_Z = 1.2816  # one-sided 90 % quantile: a coefficient (z_crit + POWER_Z) sigma is found 9 times in 10
JOINT_MAX = 3  # the strongest significant candidates of a round, tested given each other


@dataclass
class Test:
    """One candidate effect in the EKF's state: its estimate per sensor and the joint test."""

    effect: str
    sensors: list[str]
    value: np.ndarray
    sigma: np.ndarray
    chi2: float
    dof: int
    p_value: float
    nis: dict
    posterior: tuple = ()  # (c, C): the block's posterior mean and covariance, prior included
    consistency: float = np.nan  # mean over the sensors of the NIS with gated updates at the gate (_consistency)
    log_rms: float = np.nan  # mean over the sensors of ln(innovation rms) (_log_rms)

    @property
    def log_p(self) -> float:
        """ln p, exact where p underflows (a model that lacks a large effect gives chi2 in the 1e4s)."""
        return float(stats.chi2.logsf(self.chi2, self.dof))

    def z(self) -> np.ndarray:
        """Estimate over sigma, per sensor."""
        return self.value / self.sigma


@dataclass
class EkfFinding:
    """An effect found on the EKF path."""

    effect: str
    regressor: str
    sensors: list[str]
    coefficient: dict  # sensor -> {value, sigma, z}
    chi2: float
    dof: int
    p_value: float
    threshold_p: float
    halves_z: dict  # "first"/"second" -> matched-filter z of the named sensors, along the whole pass's pattern


@dataclass
class EkfLoopResult:
    """What the EKF path found, what it tried, and its detection limits on this pass."""

    found: list[EkfFinding] = field(default_factory=list)
    tried: list[list[dict]] = field(default_factory=list)
    detection_limit: dict = field(default_factory=dict)  # effect -> sensor -> magnitude found 9 times in 10
    priors: dict = field(default_factory=dict)  # effect -> prior sigma the model file gives it


ROTOR_AXES = ("x", "y", "z")  # the components of an internal rotor's k (model_file.ROTOR names the candidate)


def is_rotor(effect: str) -> bool:
    """Whether a candidate is an internal rotor on an auxiliary channel."""
    return effect.startswith(ROTOR)


def candidates(model: str | Path | None, body: Body, aux_channels: tuple[str, ...] = (),
               housekeeping: bool = True) -> list[str]:
    """Registry effects the EKF can carry and the model file does not declare yet, and an internal
    rotor on each auxiliary channel while the model has none. Without housekeeping, only the
    effects whose regressor the state gives (the others would be regressed on nothing)."""
    have = set(declared(model))
    out = [e.name for e in sorted(fx.REGISTRY.values(), key=lambda e: e.name)
           if e.target in ("accel", "gyro") and e.name not in have and can_estimate(e.name, body)
           and (housekeeping or e.state_dependent)]
    if rotor_channel(model) is None:
        out += [f"{ROTOR}{ch}" for ch in aux_channels]
    return out


def realistic(effect: str, model: str | Path | None) -> float:
    """The magnitude the effect's prior is built on: the registry's, or for a rotor a tenth of the
    model file's rotor_momentum_kg_m2 prior (a flywheel and a reaction wheel differ by 1e4)."""
    return rotor_prior(model) / 10.0 if is_rotor(effect) else abs(fx.get(effect).default)


def regressor_name(effect: str) -> str:
    """What the effect's coefficient multiplies."""
    if is_rotor(effect):
        return f"{effect[len(ROTOR):]} (h = k w and h' = k w' in Euler's equations)"
    return fx.get(effect).regressor_name


def _block(effect: str) -> str:
    return "rotor_momentum_kg_m2" if is_rotor(effect) else f"{fx.get(effect).target}_term.{effect}"


def _test(effect: str, body: Body, L, x: np.ndarray, P: np.ndarray, nis: dict) -> Test:
    """The effect's estimate in (x, P): per sensor without the prior's pull, and the joint chi-squared."""
    sl = L.slices[_block(effect)]
    c, C = x[sl].copy(), P[sl, sl].copy()
    value, sigma = without_prior(c, np.diag(C), L.initial_sigma[sl] ** 2)
    chi2 = float(c @ np.linalg.solve(C, c))
    if is_rotor(effect):
        names = list(ROTOR_AXES)
    else:
        names = list(body.accel_names) if fx.get(effect).target == "accel" else list(fx.GYRO_AXES)
    return Test(effect, names, value, sigma, chi2, len(c), float(stats.chi2.sf(chi2, len(c))), nis, (c, C))


def test_effect(path: str | Path, model: str | Path | None, effect: str, body: Body, workdir: Path,
                window_s: tuple[float, float] | None = None, afresh_at_s: float | None = None,
                noise_window_s: tuple[float, float] | None = None) -> Test | tuple[Test, Test] | None:
    """Replay with the effect's coefficients in the state; the joint chi-squared of their estimate.

    With afresh_at_s, the coefficients start again from their prior at that time (the rest of the
    state carries on): returns the tests on the data before it and on the data after it. None
    when the filter with the effect diverges (the effect cannot be tested on these data).
    """
    m = write_model(model, [effect], workdir / f"with_{effect.replace(':', '_')}.toml")
    afresh = None if afresh_at_s is None else (afresh_at_s, _block(effect))
    try:
        run = replay(path, m, body, window_s=window_s, afresh_at=afresh, noise_window_s=noise_window_s)
    except FloatingPointError:
        return None
    nis = dict(zip(list(body.accel_names) + list(body.gyro.names), mean_nis(run.stats).tolist()))
    L = run.model.layout
    final = _test(effect, body, L, run.x, run.P, nis)
    final.consistency, final.log_rms = _consistency(run), _log_rms(run)
    if afresh_at_s is None:
        return final
    if run.before_afresh is None:
        raise ValueError(f"{path}: no telemetry after {afresh_at_s:.1f} s to test {effect} on")
    return _test(effect, body, L, *run.before_afresh, nis), final


def without_prior(c: np.ndarray, var: np.ndarray, prior_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each coefficient's estimate from the data alone, from its posterior (c, var) and its zero-mean prior.

    Information adds: 1/var = 1/prior + 1/var_d, the data's information about this coefficient
    with every other state held by its prior (the other sensors' coefficients included), and
    c / var = c_d / var_d. So c_d = c var_d / var, free of the prior's pull toward zero (which
    halves an effect whose data sigma is near its prior sigma). A coefficient the data leave
    undetermined (var within 1e-6 of the prior) gets sigma inf.
    """
    info = 1.0 / var - 1.0 / prior_var
    ok = info > 1e-6 / prior_var
    var_d = np.where(ok, 1.0 / np.where(ok, info, 1.0), np.inf)
    value = np.where(ok, c * np.where(ok, var_d, 0.0) / var, 0.0)
    return value, np.sqrt(var_d)


def _rotor_halves(path, model, effect, body, wd, full: Test, first_window, span) -> tuple[Test, Test] | None:
    """A rotor's halves: the first filtered alone, the second as what the whole window adds to it.

    A rotor's k cannot restart mid-window as an error term does: at zero, with the rotor spinning
    and braking, the heavier bodies' filters lose the throw. So the second half's estimate is the
    information the whole window's posterior holds beyond the first half's, per component of k
    (c_d = var_d (c_f / var_f - c_h / var_h), 1 / var_d = 1 / var_f - 1 / var_h), exact for a
    linear filter.
    """
    # The first half with the whole window's measured noise: with its own (the flywheel idle,
    # less vibration) its k came out surer than the whole window's, and the subtraction had
    # nothing left for the second half.
    first = test_effect(path, model, effect, body, wd, window_s=first_window, noise_window_s=span)
    if first is None:
        return None
    # Per component, like without_prior: a full-matrix subtraction is not positive definite where
    # the first half already holds all there is on some direction of k.
    (cf, Cf), (ch, Ch) = full.posterior, first.posterior
    vf, vh = np.diag(Cf), np.diag(Ch)
    info = 1.0 / vf - 1.0 / vh
    ok = info > 1e-6 / vh
    var_d = np.where(ok, 1.0 / np.where(ok, info, 1.0), np.inf)
    cd = np.where(ok, (cf / vf - ch / vh) * np.where(ok, var_d, 0.0), 0.0)
    chi2 = float(np.sum(np.where(ok, cd ** 2 / np.where(ok, var_d, 1.0), 0.0)))
    second = Test(effect, full.sensors, cd, np.sqrt(var_d), chi2, full.dof,
                  float(stats.chi2.sf(chi2, full.dof)), full.nis, (cd, np.diag(var_d)))
    return first, second


def _consistency(run) -> float:
    """The mean over the sensors of the NIS of every update offered, a gated one counted at the
    gate (its own NIS is not kept: a lower bound). The accepted updates' NIS alone would reward a
    model that gets more of its updates gated out."""
    c, gate = counters(run.stats), run.model.gate_chi2
    return float(np.mean((c.nis_sum + gate * c.rejected) / np.maximum(c.accepted + c.rejected, 1)))


def _log_rms(run) -> float:
    """The mean over the sensors of ln(rms of the innovations of every update offered, gated ones
    too): a lower NIS alone could come from a wider covariance rather than a better fit, and the
    accepted updates' rms alone rewards a model that gets its worst innovations gated out (on a
    throw cut 0.45 s after release the rigid model gated out 32 % and so looked 17 % better than
    the rotor)."""
    return float(np.mean(np.log(offered_rms(run.stats) + 1e-300)))


def _fit_quality(path, model, body: Body) -> tuple[float, float]:
    """(_consistency, _log_rms) of the filter with this model file ((inf, inf) if it diverges)."""
    try:
        run = replay(path, model, body)
    except FloatingPointError:
        return float("inf"), float("inf")
    return _consistency(run), _log_rms(run)


def _time_span_s(path) -> tuple[float, float]:
    rec = Recording(path)
    return min(c.start_ns for c in rec.chunks) / 1e9, max(c.end_ns for c in rec.chunks) / 1e9 + 1e-3


def _test_all(path, model, pool: list[str], body: Body, wd: Path, workers: int) -> list:
    """test_effect for each candidate of a round: independent replays, on `workers` processes."""
    if workers <= 1 or len(pool) <= 1:
        return [test_effect(path, model, n, body, wd) for n in pool]
    # fork: the workers inherit the loaded modules and the compiled kernels (no second start-up)
    with ProcessPoolExecutor(max_workers=min(workers, len(pool)), mp_context=multiprocessing.get_context("fork")) as ex:
        return list(ex.map(test_effect, *zip(*[(path, model, n, body, wd) for n in pool])))


def run(path: str | Path, body: Body, model: str | Path | None = None, alpha: float = ALPHA,
        say: Callable[[str], None] = lambda _s: None, workdir: str | Path | None = None,
        workers: int = 1) -> EkfLoopResult:
    """Rounds of candidate tests on the EKF until nothing significant remains (the model files in workdir);
    a round's candidates are replayed on `workers` processes."""
    rec = Recording(path)
    aux = tuple(rec.read_series([AUX_TOPIC])[0][AUX_TOPIC].accel_names) if AUX_TOPIC in rec.topics else ()
    housekeeping = "/mss/housekeeping" in rec.topics
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    wd = Path(workdir) if workdir is not None else Path(tmp.name)
    wd.mkdir(parents=True, exist_ok=True)
    out = EkfLoopResult()
    current = model
    added: list[str] = []
    t0, t1 = recording_window_s(rec) or _time_span_s(path)
    # Where a speed channel exists, the rotor's own model is tried first, alone: the flywheel is
    # the known large effect, and with it unmodelled a smaller candidate (a scale, K2) can take
    # part of its signature and make the throw worse.
    rotor_only, limits_done = bool(aux), False
    try:
        for rnd in range(MAX_ROUNDS + bool(aux)):
            pool = candidates(current, body, aux, housekeeping)
            if not pool:
                break
            rotors = [n for n in pool if is_rotor(n)] if rotor_only else []
            rotor_only = False
            full_round = not rotors or len(rotors) == len(pool)
            if not full_round:
                pool = rotors
            # Without housekeeping there is no batch path to confirm a finding: it must also make
            # the filter fit better (a lower mean NIS, gated updates counted, and lower innovations).
            base_fit = None if housekeeping else _fit_quality(path, current, body)
            tests, diverged = {}, []
            say(f"EKF path, round {rnd + 1}: {', '.join(pool)}, each in the state"
                + (f" ({min(workers, len(pool))} at a time)" if workers > 1 else ""))
            for name, t in zip(pool, _test_all(path, current, pool, body, wd, workers)):
                if t is None:
                    diverged.append(name)
                else:
                    tests[name] = t
            if not tests:
                if not full_round:
                    continue
                break
            K = len(pool)
            p_thr = alpha / K
            k_max = max(t.dof for t in tests.values())
            z_thr = float(stats.norm.isf(alpha / (2 * K * k_max)))
            if not full_round or not limits_done:  # each candidate's limit from the first round it is tried in
                limits_done = limits_done or full_round
                for n, t in tests.items():
                    out.detection_limit.setdefault(n, dict(zip(t.sensors, ((z_thr + POWER_Z) * t.sigma).tolist())))
            out.tried.append([{"effect": n, "chi2": t.chi2, "dof": t.dof, "p": t.p_value,
                               "max_abs_z": float(np.max(np.abs(t.z())))} for n, t in tests.items()]
                             + [{"effect": n, "diverged": True} for n in diverged])
            best = None
            order = sorted(tests.items(), key=lambda kv: kv[1].log_p)
            significant = [n for n, t in order if t.p_value < p_thr and _named(t, z_thr, realistic(n, current))]
            if len(significant) > 1:
                # Confounded effects (a spin-plane tilt, K2 and a gyro scale all change the
                # centripetal readings in step) are taken by their evidence given each other.
                given = joint_tests(path, current, significant[:JOINT_MAX], body, wd)
                if given is not None:
                    for d in out.tried[-1]:
                        if d["effect"] in given:
                            g = given[d["effect"]]
                            d["given_the_others"] = {"chi2": g.chi2, "p": g.p_value, "with": significant[:JOINT_MAX]}
                    rank = {n: g.log_p for n, g in given.items()}
                    order = sorted(order, key=lambda kv: (rank.get(kv[0], 0.0), kv[1].log_p))
            for n, t in order:
                if t.p_value >= p_thr:
                    continue
                named = _named(t, z_thr, realistic(n, current))
                if not named:
                    continue
                if base_fit is not None and (t.consistency >= base_fit[0] or t.log_rms >= base_fit[1]):
                    say(f"EKF path: {n} significant (chi2 {t.chi2:.1f}) but the filter fits no better with it "
                        f"(mean NIS, gated updates at the gate: {t.consistency:.2f} against {base_fit[0]:.2f}; "
                        f"innovation rms x {np.exp(t.log_rms - base_fit[1]):.3f})")
                    continue
                halves = _replicate(path, current, n, body, wd, named, t, (t0, t1))
                if halves is None:
                    say(f"EKF path: {n} significant (chi2 {t.chi2:.1f}) but not replicated in both halves")
                    continue
                best = (n, t, named, halves, p_thr)
                break
            if best is None:
                if not full_round:
                    continue  # the rotor alone explains nothing: every candidate next
                break
            n, t, named, halves, p_thr = best
            out.found.append(EkfFinding(
                n, regressor_name(n), [t.sensors[j] for j in named],
                {t.sensors[j]: {"value": float(t.value[j]), "sigma": float(t.sigma[j]), "z": float(t.z()[j])}
                 for j in range(t.dof)}, t.chi2, t.dof, t.p_value, p_thr, halves))
            say(f"EKF path: found {n} on {', '.join(out.found[-1].sensors)} (chi2 {t.chi2:.1f} on {t.dof} dof)")
            added.append(n)
            # The prior of a found effect: wide against what was found, so that it does not pull it
            # (10x with housekeeping). A rotor, and on a short throw every effect, keeps the prior
            # it was tested with where that holds the estimate within its sigma, else 3x the
            # estimate: a model file wider than the filter tested is a different, less stable
            # filter (a rotor's wider prior loses the throw at the first spin-up, docs/method.md;
            # a resampled throw's rotor written at 3x |k|, 5e-6 against the tested 3e-6, gave a
            # mean NIS of 4.7 where the tested filter gave 1.3).
            found_max = float(np.max(np.abs(t.value[named])))
            tested = 10.0 * realistic(n, current)
            if not housekeeping or is_rotor(n):
                out.priors[n] = tested if found_max <= tested else 3.0 * found_max
            else:
                out.priors[n] = max(tested, 10.0 * found_max)
            current = write_model(model, added, wd / f"model_round{rnd + 1}.toml", out.priors)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return out


def _named(t: Test, z_thr: float, realistic_magnitude: float) -> list[int]:
    """The sensors beyond the corrected z whose coefficient is plausible for the effect."""
    return [j for j in range(t.dof) if abs(t.z()[j]) > z_thr and abs(t.value[j]) <= PLAUSIBLE * realistic_magnitude]


def joint_tests(path: str | Path, model: str | Path | None, effects: list[str], body: Body,
                workdir: Path) -> dict[str, Test] | None:
    """One replay with all `effects` in the state: each one's test given the others (its block's
    marginal of the joint posterior, a Wald test with the others free). None if that filter diverges."""
    m = write_model(model, list(effects), workdir / "joint.toml")
    try:
        run = replay(path, m, body)
    except FloatingPointError:
        return None
    L = run.model.layout
    return {e: _test(e, body, L, run.x, run.P, {}) for e in effects}


HALF_SPLIT_BOUNDS = (0.25, 0.75)  # a rotor's halves split no nearer an end than this fraction of the window
SPLIT_LOWPASS_HZ = 40.0  # the speed's change is summed in the free-flight detector's band


def _excitation_midpoint_s(path, channel: str, span: tuple[float, float]) -> float:
    """Where a rotor's halves split, s: the time by which its speed channel has made half of its
    total change over the window (sum of |dw|), within HALF_SPLIT_BOUNDS of the window.

    A rotor's k is seen where its speed changes (h' = k w') far more than at a steady speed; split
    at the window's middle, a throw cut 0.45 s after release has the flywheel idle through its
    first half, which then says nothing of k and was counted as a failed replication (14 of 32
    cut throws). Split by the change, each half holds half of the rotor's excitation."""
    lo, hi = (span[0] + f * (span[1] - span[0]) for f in HALF_SPLIT_BOUNDS)
    aux = Recording(path).read(*span).aux
    if aux is None or channel not in aux.accel_names or len(aux.t_ns) < 3:
        return 0.5 * (span[0] + span[1])
    # In the detector's band (40 Hz): the speed telemetry's jitter at idle, summed sample by
    # sample, is as large as a spin-up's change.
    t = aux.t_ns.astype(float) / 1e9
    w = lowpass_with_rate(t, aux.value[:, aux.accel_names.index(channel)].astype(float), SPLIT_LOWPASS_HZ)[0]
    change = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(w)))])
    if change[-1] <= 0:
        return 0.5 * (span[0] + span[1])
    t_half = float(aux.t_ns[np.searchsorted(change, 0.5 * change[-1])]) / 1e9
    return min(max(t_half, lo), hi)


def _replicate(path, model, effect, body, wd, named, full: Test, span) -> dict | None:
    """Each half of the pass on its own, along the whole pass's pattern: None unless both halves show it.

    One replay: the effect's coefficients start again from their prior at mid-pass while the rest
    of the state carries on, so the second half is not a cold start (a filter started mid-pass,
    at a high spin plateau, is inconsistent for its first hour and made z of 10-25 on sensors
    with no effect at all); the coefficients at mid-pass are the first half's.

    Per half, the named sensors' coefficients are fitted as a multiple s of the whole pass's
    (inverse-variance weights): z = s / sigma_s is the matched-filter evidence, which pools the
    sensors, so that a half where each sensor alone is weak (the heating is in the first half)
    still counts. Both halves must have z >= HALF_Z and s within a factor HALF_RATIO of 1.
    """
    c = full.value[named]
    mid = 0.5 * (span[0] + span[1])
    if is_rotor(effect):
        mid = _excitation_midpoint_s(path, effect[len(ROTOR):], span)
        halves = _rotor_halves(path, model, effect, body, wd, full, (span[0], mid), span)
    else:
        halves = test_effect(path, model, effect, body, wd, afresh_at_s=mid)
    if halves is None or any(h is None for h in halves):
        return None  # the filter diverges on a half: not replicated
    zs, fits = {}, []
    for label, h in zip(("first", "second"), halves):
        wgt = c * c / h.sigma[named] ** 2
        info = float(wgt.sum())
        if not np.isfinite(info) or info <= 0:
            return None
        s_hat = float(np.sum(h.value[named] * c / h.sigma[named] ** 2) / info)
        sig = 1.0 / np.sqrt(info)
        zs[label] = s_hat / sig
        fits.append((s_hat, sig))
    if not all(z >= HALF_Z for z in zs.values()):
        return None
    # The same effect at a like magnitude in each half; not within their sigmas, which a strong
    # effect resolves finer than the model is exact (the thermal lag: 0.7 and 1.1 of the whole
    # pass's on the two halves, at chi2 500).
    if not all(1.0 / HALF_RATIO <= s_hat <= HALF_RATIO for s_hat, _ in fits):
        return None
    return zs


class EkfStatePath:
    """Each registry effect the EKF can carry (and a rotor on each auxiliary channel), in its state."""

    name, stage = "ekf", "registry"

    def applies(self, p: PassContext) -> bool:
        """Wherever the EKF runs: asked for, or the pass has no batch intervals (then it is the only path)."""
        return p.ekf or not p.has_intervals

    def gather(self, p: PassContext, model=None) -> Evidence:
        """The rounds of candidate tests (EkfLoopResult), the model files in a temporary folder."""
        body = p.body or Recording(p.path).body()
        with tempfile.TemporaryDirectory() as tmp:
            p.say("the loop on the EKF: each candidate effect in its state")
            er = run(p.path, body, model, p.alpha, p.say, Path(tmp) / "ekf", p.workers)
        return Evidence(self.name, self.stage, er)
