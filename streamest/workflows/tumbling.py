"""The tumbling-body report: per configuration, the IMU's offset from the c.m., the whole body's
inertia and an attached object's inertia, from the EKF with the flywheel in its state.

Absolute inertia. Euler's equations with an internal rotor, J Omega' + Omega x (J Omega + h) =
tau - h', are homogeneous in (J, h, tau): the filter, whose major moment C is the body file's,
estimates the rotor's k = J_r axis at the scale C_prior / C_true. With J_r known, the scale is
s = J_r / |k| and the absolute tensor J = s J_filter, J_filter = Q diag(A/C, B/C, 1) Q^T C_prior.

J_r is calibrated as the dataset's authors do, on a body of known inertia (the proof body): per
calibration set, with the device's J_dev = J_r G_dev (G = J_filter / |k| averaged over its
device-only throws) and each proof-body throw's total J_r G_j, the proof body about its own c.m. is

    J_pb,j = J_r (G_j - G_dev) - m_dev PA(c_dev - c_j) - m_pb PA(c_pb,j - c_j),

PA(r) = |r|^2 I - r r^T (parallel axes), c the c.m.s in the IMU frame (the EKF's cm_m; the
object's from the masses, c_pb = (M c_j - m_dev c_dev) / m_pb). J_r is the least-squares fit of
the diagonal to the proof body's known tensor, and the same formula with that J_r gives every
other object's inertia. Inputs: the masses (weighed) and the proof body's tensor (the standard);
the grid objects' tensors in truth.toml only score the result. A throw whose mean NIS exceeds
NIS_GATE, or with more than REJECTED_GATE of its updates gated out, is one the filter did not
follow, and is not used to calibrate.
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..config.builtin import builtin_path
from ..config.tables import Table
from ..ekf.models import inertia
from ..ekf.output import summary
from ..ekf.replay import replay
from ..interval_method.throw_fit import fit_throw
from ..model.inertia import principal_axes
from ..telemetry.mcap_io import Recording
from .diagnosis.model_file import write_model

RIGID_MODEL = "filter_tumbling.toml"
ROTOR = "internal_rotor:flywheel_rad_s"
NIS_GATE = 3.0  # a throw whose mean NIS is above this is one the filter did not follow: not used to calibrate
REJECTED_GATE = 0.10  # nor one with more than this fraction of its updates gated out (the NIS counts only the rest)
AUTHORS = "object inertia within 2-9 %, principal axes within 2-3 degrees on the prelim tests (the dataset's authors)"


@dataclass
class Throw:
    """One free flight through the EKF with the flywheel in its state."""

    log: str
    set: str
    config: str
    cm_m: np.ndarray  # the c.m. in the IMU frame (the IMU's offset from the c.m. is -cm_m)
    cm_sigma_m: np.ndarray
    k_kg_m2: np.ndarray  # the rotor's momentum per unit speed at the filter's scale
    k_sigma_kg_m2: np.ndarray
    J_filter_kg_m2: np.ndarray  # the tensor at the filter's scale (C = the body file's)
    nis: dict
    kept_pass: int = 0  # which pass of replay_iterated was kept
    rejected_fraction: float = 0.0  # of the updates offered, those the gate refused
    G_batch: np.ndarray | None = None  # J / J_r from the batch path (interval_method/throw_fit.py)
    G_batch_sigma: np.ndarray | None = None
    G_sigma: np.ndarray | None = None  # the EKF's 1-sigma of J / |k| (g_sigma)

    @property
    def followed(self) -> bool:
        """Whether the filter followed the throw: mean NIS and the gate's refusals within bounds."""
        return follows(float(np.mean(list(self.nis.values()))), self.rejected_fraction)

    @property
    def scaled(self) -> bool:
        """Whether the rotor's k is measured (|k| > 5 sigma): only then is the scale, and so the
        absolute inertia, known (a throw whose flywheel is still gives offsets only)."""
        return bool(np.linalg.norm(self.k_kg_m2) > 5.0 * np.linalg.norm(self.k_sigma_kg_m2))


def pa(r: np.ndarray) -> np.ndarray:
    """The parallel-axis tensor |r|^2 I - r r^T (times a mass: the shift of an inertia by r)."""
    r = np.asarray(r, float)
    return (r @ r) * np.eye(3) - np.outer(r, r)


def _inertia(ratios: np.ndarray, theta: np.ndarray, body) -> np.ndarray:
    J, Ji, M, Q = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    inertia(principal_axes(body.preflight_inertia_kg_m2).axes, body.preflight_major_moment_kg_m2, ratios, theta, J, Ji, M, Q)
    return J


def filter_inertia(final: dict, body) -> np.ndarray:
    """J_filter from a replay summary's final inertia ratios and axes (ekf.models.inertia)."""
    ratios = np.array([final["inertia_ratios"]["A_over_C"]["value"], final["inertia_ratios"]["B_over_C"]["value"]])
    theta = np.array(final["inertia_axes_rad"]["value"]) if "inertia_axes_rad" in final else np.zeros(3)
    return _inertia(ratios, theta, body)


def g_sigma(run, body) -> np.ndarray | None:
    """The 1-sigma of G = J / |k|'s elements (3, 3) from the run's covariance of its inertia ratios,
    axes and rotor k (to first order, central differences); None without k in the state."""
    L = run.model.layout
    if not L.has("rotor_momentum_kg_m2") or not L.has("inertia_ratios") \
            or np.linalg.norm(run.x[L.slices["rotor_momentum_kg_m2"]]) == 0:
        return None
    blocks = [b for b in ("inertia_ratios", "inertia_axes_rad", "rotor_momentum_kg_m2") if L.has(b)]
    idx = np.concatenate([np.arange(L.slices[b].start, L.slices[b].stop) for b in blocks])

    def G(x: np.ndarray) -> np.ndarray:
        theta = x[L.slices["inertia_axes_rad"]] if L.has("inertia_axes_rad") else np.zeros(3)
        return (_inertia(x[L.slices["inertia_ratios"]], theta, body) / np.linalg.norm(x[L.slices["rotor_momentum_kg_m2"]])).ravel()

    h = 1e-3 * np.sqrt(np.maximum(np.diag(run.P)[idx], 1e-30))
    jac = np.empty((9, len(idx)))
    for j, (i, hj) in enumerate(zip(idx, h)):
        up, dn = run.x.copy(), run.x.copy()
        up[i] += hj
        dn[i] -= hj
        jac[:, j] = (G(up) - G(dn)) / (2 * hj)
    return np.sqrt(np.maximum(np.diag(jac @ run.P[np.ix_(idx, idx)] @ jac.T), 0.0)).reshape(3, 3)


def follows(nis_mean: float, rejected_fraction: float) -> bool:
    """Whether the filter followed a throw: its mean NIS and the gate's refusals within bounds."""
    return bool(nis_mean <= NIS_GATE and rejected_fraction <= REJECTED_GATE)


def rejected_fraction(s: dict) -> float:
    """Of the updates a replay summary's filter was offered, the fraction the gate refused."""
    rejected = sum(s["rejected"].values())
    return rejected / max(1, rejected + sum(s["accepted"].values()))


def followed_summary(s: dict) -> bool:
    """Whether a replay summary is of a throw the filter followed (the rule of Throw.followed)."""
    return follows(float(np.mean(list(s["nis"].values()))), rejected_fraction(s))


def replay_iterated(rec: Path, model: Path, passes: int = 3, k_ref_kg_m2: float | None = None) -> tuple[dict, int, object]:
    """The EKF over the throw, then again with its prior centred on the kept pass's inertia, c.m.
    and rotor k (the same prior sigmas): an iterated filter for a 0.6 s window, where the first
    pass's linearisation about the device's inertia is far off for a heavier body.

    With k_ref_kg_m2 (the flywheel's |k| on the device alone, about J_r), each re-centred pass also
    puts the filter in the body's own units: Euler's equations are homogeneous in (J, h, tau), so a
    filter whose major moment is the device's carries a body 20 times heavier at 1/20 of its scale,
    where the torque state's random walk is as large as the rotor's reaction and takes part of it
    (the EKF's G = J / J_r came out 5-10 % high on the grid bodies). The inertia and k are scaled
    by k_ref / |k|, which leaves G unchanged and the torque noise at the device's proportion.

    Without k_ref the pass with the lowest mean NIS is kept. With it, a re-centred pass (in the
    body's units) is kept when the filter follows it (followed_summary), whatever its NIS against
    the first pass's, whose torque state could absorb more; else the lowest mean NIS. Returns
    (summary, pass, the body it ran with)."""
    R = Recording(rec)
    body, prior = R.body(), None
    best, best_i, best_body, best_run = None, 0, body, None
    for i in range(passes):
        try:
            run = replay(rec, model, body, prior_mean=prior)
            s = summary(run, R)
        except FloatingPointError:
            s = None
        lower = best is not None and s is not None and np.mean(list(s["nis"].values())) < np.mean(list(best["nis"].values()))
        if s is not None and (best is None or (lower and (k_ref_kg_m2 is None or not followed_summary(best)))
                              or (k_ref_kg_m2 is not None and i > 0 and followed_summary(s))):
            best, best_i, best_body, best_run = s, i, body, run
        if best is None:
            break
        # The next pass is centred on this one's estimate, followed or not, unless it diverged: a
        # pass the filter did not follow can still be nearer (LOG00123's second pass gated out
        # 21 %, the third, centred on it, 0.5 %), and centred again on the kept pass the filter
        # would only repeat the pass it did not follow.
        centre, centre_body = (s, body) if s is not None else (best, best_body)
        f = centre["final"]
        k = np.array(f["rotor_momentum_kg_m2"]["value"]) if "rotor_momentum_kg_m2" in f else None
        scale = 1.0
        if k_ref_kg_m2 is not None and k is not None and np.linalg.norm(k) > 5.0 * np.linalg.norm(f["rotor_momentum_kg_m2"]["sigma"]):
            scale = k_ref_kg_m2 / float(np.linalg.norm(k))
        J = scale * filter_inertia(f, centre_body)
        body = dataclasses.replace(centre_body, preflight_inertia_kg_m2=J,
                                   preflight_major_moment_kg_m2=float(np.linalg.eigvalsh(J)[-1]),
                                   cm_predicted_m=np.array(f["cm_m"]["value"]))
        prior = None if k is None else {"rotor_momentum_kg_m2": scale * k}
    if best is None:
        raise FloatingPointError(f"{rec}: the EKF diverges on this throw")
    gs = g_sigma(best_run, best_body)  # of the kept pass only
    best["G_sigma"] = None if gs is None else gs.tolist()
    return best, best_i, best_body


def _name_parts(rec: Path) -> list[str]:
    parts = rec.stem.split("__")
    if len(parts) < 3:
        raise ValueError(f"{rec}: expected a name <set>__<config>__<LOG> (the dataset's file names)")
    return parts


def run_throws(recordings: list[Path], model: Path, say: Callable[[str], None], passes: int = 3,
               left_out: list[dict] | None = None) -> list[Throw]:
    """Each recording through the iterated EKF; names set__config__LOG as the dataset's. A throw the
    filter cannot be run on (it diverges on every pass, too few frames) is left out with its reason
    in `left_out`, and the others go on: one bad throw never stops the report."""
    names = [_name_parts(rec) for rec in recordings]  # every name checked before any work
    # The device-only throws first, in the filter's units (the body file's): their median |k| is
    # the flywheel's, which puts every other throw's re-centred passes in its own units.
    order = sorted(range(len(recordings)), key=lambda i: names[i][1] != "device_only")
    done: dict[int, Throw] = {}
    k_dev: list[float] = []
    for i in order:
        rec, parts = recordings[i], names[i]
        k_ref = float(np.median(k_dev)) if k_dev and parts[1] != "device_only" else None
        t = _throw(rec, parts, model, say, passes, k_ref, left_out)
        if t is None:
            continue
        done[i] = t
        if parts[1] == "device_only" and t.scaled and t.followed:
            k_dev.append(float(np.linalg.norm(t.k_kg_m2)))
    return [done[i] for i in sorted(done)]


def _throw(rec: Path, parts: list[str], model: Path, say: Callable[[str], None], passes: int,
           k_ref: float | None, left_out: list[dict] | None) -> Throw | None:
    """One throw through the iterated EKF and the batch fit; None (and its reason in left_out) if it cannot be run."""
    name = rec.stem
    say(f"{name}: the EKF with the flywheel")
    try:
        s, kept, body = replay_iterated(rec, model, passes, k_ref)
    except (FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        say(f"{name}: left out ({exc})")
        if left_out is not None:
            left_out.append({"log": name, "set": parts[0], "config": parts[1], "reason": str(exc)})
        return None
    f = s["final"]
    k = np.array(f["rotor_momentum_kg_m2"]["value"])
    # The batch path, about the rotor axis the EKF found (the diagnosis' k direction).
    try:
        fit = fit_throw(rec, ROTOR.split(":", 1)[1], k) if np.linalg.norm(k) > 0 else None
    except (ValueError, np.linalg.LinAlgError) as exc:
        say(f"{name}: no batch fit ({exc})")
        fit = None
    return Throw(name, parts[0], parts[1], np.array(f["cm_m"]["value"]), np.array(f["cm_m"]["sigma"]),
                 k, np.array(f["rotor_momentum_kg_m2"]["sigma"]), filter_inertia(f, body), s["nis"], kept,
                 rejected_fraction(s),
                 None if fit is None else fit.G, None if fit is None else fit.G_sigma,
                 None if s.get("G_sigma") is None else np.array(s["G_sigma"]))


ESTIMATORS = ("batch", "ekf")


def _g(t: Throw, est: str = "ekf") -> np.ndarray:
    """J / J_r of a throw from one estimator: the batch fit's, or the EKF's tensor over |k|."""
    return t.G_batch if est == "batch" else t.J_filter_kg_m2 / np.linalg.norm(t.k_kg_m2)


def _w(t: Throw, est: str) -> np.ndarray:
    """Per diagonal element, the weight of a throw's G in averages and in the J_r fit: 1 / sigma^2
    of each estimator's own (a throw turning mostly about z fixes xx and yy poorly). With equal
    weights the EKF's prelim J_r came out 1.561e-6, pulled down by LOG00071's xx and yy, where the
    proof body's zz gives 1.57-1.62e-6 (docs/method.md)."""
    sig = t.G_batch_sigma if est == "batch" else t.G_sigma
    return 1.0 / np.diag(sig) ** 2 if sig is not None else np.ones(3)


def _wmean(tensors: list[np.ndarray], weights: list[np.ndarray]) -> np.ndarray:
    """Mean of tensors, their diagonals weighted per element (off-diagonals plain)."""
    J = np.mean(tensors, axis=0)
    w = np.array(weights)
    np.fill_diagonal(J, np.sum(w * np.array([np.diag(x) for x in tensors]), axis=0) / w.sum(axis=0))
    return J


def _mean_g(ts: list[Throw], est: str) -> np.ndarray:
    """The weighted mean of the throws' G."""
    return _wmean([_g(t, est) for t in ts], [_w(t, est) for t in ts])


def object_inertia(j_r: float, total: Throw, g_dev: np.ndarray, c_dev: np.ndarray, m_dev: float,
                   m_obj: float, est: str = "ekf") -> np.ndarray:
    """An attached object's tensor about its own c.m. (IMU-frame axes), by the procedure above."""
    c_tot = total.cm_m
    c_obj = ((m_dev + m_obj) * c_tot - m_dev * c_dev) / m_obj
    return j_r * (_g(total, est) - g_dev) - m_dev * pa(c_dev - c_tot) - m_obj * pa(c_obj - c_tot)


def pa_sigma_kg_m2(total: Throw, c_dev: np.ndarray, m_dev: float, m_obj: float) -> np.ndarray:
    """Per diagonal element, the 1-sigma (kg m^2) of object_inertia's parallel-axis terms from the
    throw's c.m. sigma (independent normal components).

    The two terms are m_dev (1 + m_dev / m_obj) PA(d), d = c_tot - c_dev (c_obj - c_tot = m_dev d /
    m_obj), and the diagonal of PA(d) is |d|^2 - d_i^2: element i is the sum of d_j^2 over j != i,
    and d_j^2 has the variance 4 d_j^2 s_j^2 + 2 s_j^4 (the second term is 13 % of the sigma where
    s_j is 0.7 d_j, as on the slow proof-body throws). On a slow throw the term is most of xx and
    yy (the prelim proof body's LOG00071: 6.4 times the rotor's term in xx) and the c.m. least
    sure (12 mm in z), which the fit's sigma of G knows nothing of."""
    d = np.asarray(total.cm_m, float) - np.asarray(c_dev, float)
    s = np.asarray(total.cm_sigma_m, float)
    mu = m_dev * (1.0 + m_dev / m_obj)
    part = mu ** 2 * (4.0 * d ** 2 * s ** 2 + 2.0 * s ** 4)  # var of mu d_j^2, in every element but j's own
    return np.sqrt(part.sum() - part)


def _w_obj(t: Throw, est: str, j_r: float, c_dev: np.ndarray, m_dev: float, m_obj: float) -> np.ndarray:
    """Per diagonal element, the weight of a throw's object tensor (or its proof-body residual):
    1 / sigma^2 in G's units of J_r G and the parallel-axis terms together."""
    return 1.0 / (1.0 / _w(t, est) + (pa_sigma_kg_m2(t, c_dev, m_dev, m_obj) / j_r) ** 2)


def calibrate_rotor(proof: list[Throw], g_dev: np.ndarray, c_dev: np.ndarray, m_dev: float, m_pb: float,
                    J_pb: np.ndarray, est: str = "ekf") -> float:
    """J_r (kg m^2) fitted so that the proof-body throws give its known tensor (weighted least
    squares, diagonal). Each element's weight counts the parallel-axis terms' sigma beside G's
    (pa_sigma_kg_m2), which depends on J_r: three passes from the weights of G alone."""
    j_r = None
    for _ in range(3):
        num = den = 0.0
        for t in proof:
            c_obj = ((m_dev + m_pb) * t.cm_m - m_dev * c_dev) / m_pb
            g = np.diag(_g(t, est) - g_dev)
            p = np.diag(m_dev * pa(c_dev - t.cm_m) + m_pb * pa(c_obj - t.cm_m))
            w = _w(t, est) if j_r is None else _w_obj(t, est, j_r, c_dev, m_dev, m_pb)
            num += float(np.sum(w * g * (np.diag(J_pb) + p)))
            den += float(np.sum(w * g * g))
        j_r = num / den
    return j_r


def principal_angle_deg(J_est: np.ndarray, J_true: np.ndarray) -> float:
    """The largest angle between matching principal axes (by moment order), degrees."""
    _, Ve = np.linalg.eigh(J_est)
    _, Vt = np.linalg.eigh(J_true)
    return float(np.degrees(np.max(np.arccos(np.clip(np.abs(np.sum(Ve * Vt, axis=0)), 0.0, 1.0)))))


CALIBRATION_SETS = ("final_calibration", "prelim_calibration")


def calibration_set_for(key: str, truth: dict, calibrated: dict) -> str | None:
    """The calibration set for a configuration's throws, among those calibrated: the one truth.toml
    names for it; else the one of its own campaign (final_tests -> final_calibration); else either,
    the final first. None when no calibrated set is left."""
    named = truth.get("configs", {}).get(key, {}).get("calibration_set")
    own = key.split("__", 1)[0].rsplit("_", 1)[0] + "_calibration"
    for cand in (named, own, *CALIBRATION_SETS):
        if cand in calibrated:
            return cand
    return None


def object_estimate(est: str, followed: dict, truth: dict, key: str, j_r: float, device_set: str) -> dict | None:
    """A configuration's object tensor (device removed) from its followed throws, with the flywheel's
    J_r given (calibrated on any set) and the device as thrown in `device_set` (its device-only
    throws: G and c.m.; its mass from truth.toml); scored against truth.toml's tensor. None
    without throws to use."""
    c = truth["configs"][key]
    dev, ts = followed.get(f"{device_set}__device_only", []), followed.get(key, [])
    if not dev or not ts:
        return None
    g_dev = _mean_g(dev, est)
    c_dev = np.mean([t.cm_m for t in dev], axis=0)
    J_true = np.array(c["object_inertia_kg_m2"])
    m_dev = truth["calibration"][device_set]["device_mass_kg"]
    ests = [object_inertia(j_r, t, g_dev, c_dev, m_dev, c["object_mass_kg"], est) for t in ts]
    ws = [_w_obj(t, est, j_r, c_dev, m_dev, c["object_mass_kg"]) for t in ts]
    J_mean = _wmean(ests, ws)
    # The batch fit's own sigma of the mean diagonal with the c.m.s' (white-residual LS: a lower bound); None for the EKF.
    sig = j_r / np.sqrt(np.sum(ws, axis=0)) if est == "batch" else None
    return {"throws": len(ts), "inertia_kg_m2": J_mean.tolist(),
            "diag_error": (np.diag(J_mean) / np.diag(J_true) - 1).tolist(),
            "diag_sigma_fraction_white_lower_bound": None if sig is None else (sig / np.diag(J_true)).tolist(),
            "diag_error_per_throw": [(np.diag(e) / np.diag(J_true) - 1).tolist() for e in ests],
            "principal_axes_error_deg": principal_angle_deg(J_mean, J_true),
            "principal_moments_error": (np.linalg.eigvalsh(J_mean) / np.linalg.eigvalsh(J_true) - 1).tolist(),
            "truth_inertia_kg_m2": J_true.tolist()}


def usable(throws: list[Throw], est: str) -> dict[str, list[Throw]]:
    """Per configuration, the throws an estimator's inertia can use: followed by the filter, the
    flywheel's k measured, and (batch) with a batch fit."""
    out: dict[str, list[Throw]] = {}
    for t in throws:
        out.setdefault(f"{t.set}__{t.config}", [])
        if t.scaled and t.followed and (est != "batch" or t.G_batch is not None):
            out[f"{t.set}__{t.config}"].append(t)
    return out


def inertia_tables(est: str, by_config: dict, followed: dict, truth: dict, configs: dict) -> tuple[dict, dict]:
    """One estimator's J_r calibration, whole-body tensors (into configs) and object tensors
    (`followed`: the throws it can use, per configuration)."""
    calibration: dict = {}
    for cal_set in CALIBRATION_SETS:
        dev = followed.get(f"{cal_set}__device_only", [])
        proof = followed.get(f"{cal_set}__proof_body", [])
        if not dev or not proof:
            continue
        cal = truth["calibration"][cal_set]
        m_dev, m_pb, J_pb = cal["device_mass_kg"], cal["proof_body_mass_kg"], np.array(cal["proof_body_inertia_kg_m2"])
        g_dev = _mean_g(dev, est)
        c_dev = np.mean([t.cm_m for t in dev], axis=0)
        j_r = calibrate_rotor(proof, g_dev, c_dev, m_dev, m_pb, J_pb, est)
        ref = truth["calibration"][cal_set].get("repo_procedure_estimate", {})
        entry = {"used": [t.log for t in dev + proof],
                 "not_followed": [t.log for k in (f"{cal_set}__device_only", f"{cal_set}__proof_body")
                                  for t in by_config.get(k, []) if t not in dev + proof],
                 "flywheel_inertia_kg_m2": j_r, "device_inertia_kg_m2": (j_r * g_dev).tolist(),
                 "device_cm_from_imu_m": c_dev.tolist(),
                 "dataset_estimate": {k: ref.get(k) for k in ("flywheel_inertia_kg_m2", "device_cm_from_imu_m",
                                                              "device_inertia_kg_m2")}}
        # The proof body back from its own calibration (a check of the fit, not an independent test).
        pbs = [object_inertia(j_r, t, g_dev, c_dev, m_dev, m_pb, est) for t in proof]
        entry["proof_body_reproduced_diag_error"] = (np.diag(_wmean(pbs, [_w_obj(t, est, j_r, c_dev, m_dev, m_pb)
                                                                           for t in proof]))
                                                     / np.diag(J_pb) - 1).tolist()
        calibration[cal_set] = entry
    for key, ts in sorted(followed.items()):  # the whole body's tensor, about its c.m., IMU-frame axes
        cal_set = calibration_set_for(key, truth, calibration)
        configs[key].setdefault("calibration_set", {})[est] = cal_set
        calib = calibration.get(cal_set or "")
        if calib is None or not ts:
            continue
        Js = np.array([calib["flywheel_inertia_kg_m2"] * _g(t, est) for t in ts])
        configs[key].setdefault("body_inertia_kg_m2", {})[est] = Js.mean(axis=0).tolist()
        configs[key].setdefault("body_inertia_diag_spread_fraction", {})[est] = (np.ptp([np.diag(J) for J in Js], axis=0)
                                                                    / np.diag(Js.mean(axis=0))).tolist()
    objects = {}
    for key in sorted(by_config):
        c = truth.get("configs", {}).get(key, {})
        if "object_inertia_kg_m2" not in c or key.endswith("proof_body") or key.endswith("device_only"):
            continue
        cal_set = calibration_set_for(key, truth, calibration)
        if cal_set is None:
            continue
        o = object_estimate(est, followed, truth, key, calibration[cal_set]["flywheel_inertia_kg_m2"], cal_set)
        if o is not None:
            objects[key] = {"calibration_set": cal_set, **o}
    return calibration, objects


def check_truth(truth: dict, truth_path: str | Path, recordings: list[Path]) -> None:
    """Refuse a truth file that is not the dataset's (its [calibration.SET] and [configs.SET__CONFIG]
    tables), or that does not cover a recording's configuration: the report would be empty tables."""
    for table, example in (("calibration", "[calibration.final_calibration] device_mass_kg"),
                           ("configs", "[configs.final_calibration__device_only]")):
        if not isinstance(truth.get(table), dict) or not truth[table]:
            raise ValueError(f"{truth_path}: not the tumbling-body dataset's truth file: no [{table}.*] tables "
                             f"(expected e.g. {example}, as in ../shared/measured/tumbling-body/truth.toml)")
    for name, cal in truth["calibration"].items():
        if not isinstance(cal, dict) or "device_mass_kg" not in cal:
            raise ValueError(f"{truth_path}: [calibration.{name}] has no device_mass_kg")
    for rec in recordings:
        key = "__".join(_name_parts(rec)[:2])
        if key not in truth["configs"]:
            raise ValueError(f"{rec}: its configuration {key} is not in {truth_path} "
                             f"(which has {', '.join(sorted(truth['configs']))})")


def report(recordings: list[str | Path], truth_path: str | Path, output_dir: str | Path | None = None,
           model: str | Path | None = None, say: Callable[[str], None] = lambda _s: None) -> dict:
    """The report's results over the recordings (imported logs of the dataset), against truth.toml; output_dir
    receives the model file the throws were filtered with (model_flywheel.toml). report/tumbling_report.py
    renders them."""
    truth = Table.load(truth_path).data
    check_truth(truth, truth_path, [Path(r) for r in recordings])
    od = Path(output_dir) if output_dir is not None else None
    if od is not None:
        od.mkdir(parents=True, exist_ok=True)
    base = Path(model) if model is not None else builtin_path(RIGID_MODEL)
    with tempfile.TemporaryDirectory() as tmp:
        m = write_model(base, [ROTOR], (od if od is not None else Path(tmp)) / "model_flywheel.toml")
        left_out: list[dict] = []
        throws = run_throws([Path(r) for r in recordings], m, say, left_out=left_out)
    by_config: dict[str, list[Throw]] = {}
    for t in throws:
        by_config.setdefault(f"{t.set}__{t.config}", []).append(t)
    out: dict = {"model": str(m), "authors": AUTHORS, "configs": {}, "calibration": {}, "objects": {},
                 "left_out": left_out}
    for key, ts in sorted(by_config.items()):
        cm = np.array([t.cm_m for t in ts])
        out["configs"][key] = {"throws": [t.log for t in ts], "without_flywheel": [t.log for t in ts if not t.scaled],
                               "not_followed": [t.log for t in ts if not t.followed],
                               "imu_offset_from_cm_m": {"mean": (-cm.mean(axis=0)).tolist(),
                                                        "spread_max_minus_min": np.ptp(cm, axis=0).tolist()},
                               "nis_mean": float(np.mean([np.mean(list(t.nis.values())) for t in ts]))}
    for est in ESTIMATORS:
        out["calibration"][est], out["objects"][est] = inertia_tables(est, by_config, usable(throws, est), truth, out["configs"])

    return out
