"""The residual tracer: each sensor's EKF residual regressed on a dictionary of signals, not on a list of effects.

Input: the EKF's mean innovation per output sample (~1 s) and sensor (the filter's counters,
ekf/filter.py OUT_STATS), and the dictionary's signals at the same times (effects/traced.py),
built from the recording's housekeeping by the EKF's own causal code (preprocess/housekeeping.py
and the telemetry context, preprocess/context.py) and from the filter's state (rate, c.m.: the reading by Eq. 16). Per channel:

1. Nuisance. What the model already carries is projected out first: a constant (the bias), the
   reading (the scale factor, accelerometers) or the rate (the gyro scale and tilts), and the
   model's own linear terms (Eq. 20's temperatures, HPT, the dip, registry effects), so that a
   signal is tested for what it adds.
2. Selection, forward and sparse, ranked by evidence given each other. For each candidate d and
   the residual r, t = d.r / (sigma |d|). Innovations of a model that lacks something are not
   white, and slow regressors correlate with slow noise by chance; so each t is calibrated by its
   own spread under circular shifts of the candidate against the residual (all shifts between a
   tenth and nine tenths of the pass, from one FFT: the null distribution keeps both series'
   autocorrelation and only breaks their alignment): z = t / sd_shift(t). The best candidate
   counts if its two-sided p is below alpha / (candidates x channels) (Bonferroni) and it
   replicates on each half of the pass alone (same sign, |z| > HALF_Z). Then it joins the
   nuisance and the next round starts, up to MAX_TERMS per channel.
3. Never silent. A channel whose residual (after what was found) still fails the white-noise test
   at p < MISFIT_P (the chi-squared of window means against the noise the sample-to-sample
   differences show, at WINDOWS_S; Bonferroni over the windows) is `unexplained`, with its
   signature: spectrum peak, once- and twice-per-revolution amplitude, when in the pass, and the
   Allan deviation's slope (allantools): about -0.5 for white residue, 0 for flicker, +0.5 for a
   random walk. The slope of the innovations does not show a walk the filter's states partly
   follow (they are a walk high-passed), so the walk test is walk_evidence: the misfit on each
   half alone. A channel that passes it gets a proposal (process noise on that sensor's bias, with
   the density from the window means), tested like any model change by the caller (trace_run.py).

The batch intervals (trace_intervals) are traced jointly over the sensors, and each sensor's
interval residuals get their own white-noise test (interval_misfit: their autocorrelation in time
order against that of white data after the same projection).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ... import effects as fx
from ...config.body import Body
from ...ekf.filter import out_counters
from ...ekf.state import EkfRun
from ...model.kinematics import readings
from ...preprocess import context, dips, hk_dynamics, housekeeping, rates, revolution_phase
from ...telemetry.mcap_io import Recording
from .loop import ALPHA

MAX_TERMS = 2  # per channel
HALF_Z = 2.0
CONSISTENT_Z = 3.0  # the halves' coefficients may differ by this many of their (shift-calibrated) sigmas
MISFIT_P = 1e-3
WINDOWS_S = (60.0, 600.0)
LB_LAGS = 5  # the interval residuals' white-noise test: autocorrelations up to this lag
LB_DRAWS = 400  # white draws for that test's null
SHIFT_FRACTION = (0.1, 0.9)
N_SHIFTS = 400
WALK_HALF_P = 0.01  # a random walk: the white-noise test fails on each half of the pass alone at this p
WALK_WINDOWS_S = (60.0, 200.0, 600.0)  # windows for a walk's density
SHARED_WINDOW_S = 200.0
WALK_SHARED = 0.5  # a wander sharing a quarter of its slow variance with another sensor is not one sensor's walk
ALLAN_TAUS_S = (10.0, 2000.0)
# The interval means see the slow effects (the EKF's random walks follow part of them): every
# family but the revolution phase, which an interval mean averages out.
INTERVAL_FAMILIES = ("accel_temperature", "box_temperature", "hpt", "bus_voltage", "time", "reading", "rate")


@dataclass
class Residuals:
    """The EKF's residuals at its output samples: t_s (K,), y (K, C) (nan where not all updates were accepted)."""

    t_s: np.ndarray
    y: np.ndarray
    channels: tuple[str, ...]
    targets: tuple[str, ...]  # "accel" or "gyro" per channel
    rate_rad_s: np.ndarray  # (K, 3) the filter's rate, tank axes
    cm_m: np.ndarray  # (K, 3)


def residuals(run: EkfRun) -> Residuals:
    """Mean innovation per output sample and sensor, from the filter's counters (differences of the cumulative sums)."""
    body, L = run.body, run.model.layout
    t = np.concatenate(run.trace_t)
    X = np.concatenate(run.trace_x)
    st = np.concatenate(run.trace_stats)
    d = out_counters(np.diff(np.concatenate([np.zeros((1,) + st.shape[1:]), st]), axis=0))
    acc = d.accepted
    full = np.median(acc[acc > 0]) if np.any(acc > 0) else 1.0
    y = np.where(acc >= full, d.signed_sum / np.maximum(acc, 1), np.nan)
    # Where the accelerometers were withheld (a firing and its settling, a switch-on) the gyros'
    # updates move only the rate and the torque: their innovations there carry the manoeuvre.
    y[~np.all(acc[:, :body.n_accel] >= full, axis=1)] = np.nan
    y[0] = np.nan  # the first sample's counters start the pass
    names = tuple(body.accel_names) + tuple(body.gyro.names)
    cm = X[:, L.slices["cm_m"]] if L.has("cm_m") else np.tile(body.cm_predicted_m, (len(t), 1))
    return Residuals(t, y, names, ("accel",) * body.n_accel + ("gyro",) * 3, X[:, L.slices["rate_rad_s"]], cm)


def context_rows(rec: Recording, body: Body, t_s: np.ndarray) -> tuple[np.ndarray, object]:
    """Housekeeping rows (preprocess/housekeeping.py, with the EKF's causal dynamics) at t_s, and the housekeeping."""
    ser, _ev = rec.read_series(["/mss/housekeeping"])
    hk = ser["/mss/housekeeping"]
    deficit, _ = dips.causal_deficit(hk.t_s, hk.bus_voltage_V, None)
    slope, _ = rates.causal_slope(hk.t_s, hk.accel_temperature_degC, deficit, None)
    rows = housekeeping.rows(hk, deficit, slope, hk_dynamics.HkDynamics())
    return np.column_stack([np.interp(t_s, hk.t_s, rows[:, k]) for k in range(rows.shape[1])]), (hk, deficit)


def signal_context(rec: Recording, body: Body, res: Residuals) -> tuple[np.ndarray, dict]:
    """(rows at the samples, the block signals: time, readings by Eq. 16 from the state, gyro outputs, sun azimuth)."""
    rows, (hk, deficit) = context_rows(rec, body, res.t_s)
    S, R = body.stack("direction"), body.stack("position_m")
    zero = np.zeros_like(res.rate_rad_s)
    reading = readings(S, R, res.cm_m, res.rate_rad_s, zero, zero, zero, zero)  # the nuisance's scale regressor
    gyro = res.rate_rad_s @ body.gyro.axes.T
    tracker = revolution_phase.PhaseTracker()
    sun = revolution_phase.causal_sun_azimuth(res.t_s, res.rate_rad_s[:, 1], hk.t_s, deficit, tracker)
    return rows, {"t_s": res.t_s, "reading_m_s2": reading, "gyro_rad_s": gyro, "sun": sun}


def dictionary_values(target: str, rows: np.ndarray, sig: dict, body: Body,
                      names: list[str] | None = None) -> tuple[list[str], np.ndarray]:
    """(signal names, values (K, width, Q)) of a target's dictionary (or the given traced terms)."""
    m = body.n_accel
    sigs = [s.name for s in fx.traced.dictionary(target, tuple(body.accel_names))] if names is None else names
    terms = [fx.traced.name(target, s) for s in sigs]
    if target == "accel":
        V = context.linear_regressors(tuple(terms), rows, body, lambda: sig["sun"], t_s=sig["t_s"],
                                      gyro_rad_s=sig["gyro_rad_s"])
        return sigs, V
    ctx = context.from_rows(rows, body, lambda: sig["sun"], t_s=sig["t_s"], gyro_rad_s=sig["gyro_rad_s"])
    width = 3
    V = np.stack([np.broadcast_to(fx.get(t).regressor(ctx), (len(rows), width)) for t in terms], axis=2)
    return sigs, V


def nuisance(target: str, j: int, rows: np.ndarray, sig: dict, body: Body, model_terms: tuple[str, ...]) -> np.ndarray:
    """(K, p) what the model already carries for channel j: a constant, the reading or the rates, its linear terms."""
    K = len(rows)
    cols = [np.ones(K)]
    if target == "accel":
        cols.append(sig["reading_m_s2"][:, j])
        if model_terms:
            X = context.linear_regressors(model_terms, rows, body, lambda: sig["sun"], t_s=sig["t_s"],
                                          gyro_rad_s=sig["gyro_rad_s"])
            cols += [X[:, j, k] for k in range(X.shape[2])]
    else:
        rate = sig["gyro_rad_s"] @ np.linalg.pinv(body.gyro.axes).T
        cols += [rate[:, k] for k in range(3)]
    N = np.column_stack(cols)
    return N[:, np.ptp(N, axis=0) > 0] if N.shape[1] > 1 else N


def _project(N: np.ndarray, A: np.ndarray) -> np.ndarray:
    """A minus its least-squares fit on the columns of N."""
    coef, *_ = np.linalg.lstsq(N, A, rcond=None)
    return A - N @ coef


def _shift_spread(r: np.ndarray, D: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """Per column d of D, the spread (std) of d.r' over circular shifts of d between the SHIFT_FRACTION
    bounds (N_SHIFTS of them at most), r' = r - b d: the residual with the candidate's own fit taken
    off (under the null it is r; under the alternative the effect itself would otherwise widen its own null)."""
    K = len(r)
    lo, hi = int(SHIFT_FRACTION[0] * K), int(SHIFT_FRACTION[1] * K)
    idx = np.linspace(lo, hi, min(N_SHIFTS, max(hi - lo, 1))).astype(int)
    return _spread(r[:, None], D[:, None, :], b, idx)


def _spread(r: np.ndarray, D: np.ndarray, b: np.ndarray | None, shifts: np.ndarray) -> np.ndarray:
    """The spread over the given circular shifts (along axis 0, every column of r alike) of
    sum d[k] r'[k + s] for each candidate of D (K, M, Q) against r (K, M), r' = r - b d."""
    K = r.shape[0]
    fr = np.fft.rfft(r, n=K, axis=0)
    fd = np.fft.rfft(D, n=K, axis=0)
    cc = np.fft.irfft(np.einsum("fmk,fm->fk", np.conj(fd), fr), n=K, axis=0)  # cc[s] = sum d[k] r[k + s]
    if b is not None:
        cc = cc - b[None, :] * np.fft.irfft(np.einsum("fmk,fmk->fk", np.conj(fd), fd), n=K, axis=0)
    return cc[shifts].std(axis=0)


def _zscores(r: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coefficients, plain t, calibrated z) of r on each column of D alone (both already projected)."""
    dd = np.einsum("ij,ij->j", D, D)
    ok = dd > 0
    dr = D.T @ r
    b = np.where(ok, dr / np.where(ok, dd, 1.0), 0.0)
    sigma = r.std()
    t = np.where(ok, dr / (sigma * np.sqrt(np.where(ok, dd, 1.0))), 0.0)
    spread = _shift_spread(r, D, b)
    # A shift spread below the white-noise one would sharpen the test; only ever widen it.
    z = np.where(ok, dr / np.maximum(spread, sigma * np.sqrt(np.where(ok, dd, 1.0))), 0.0)
    return b, t, z


@dataclass
class ChannelTrace:
    """One channel's tracing: what was found, the misfit before and after, the signature if unexplained."""

    channel: str
    target: str
    found: list[dict] = field(default_factory=list)
    tried: list[dict] = field(default_factory=list)  # per round, the five best candidates
    misfit_before: dict = field(default_factory=dict)
    misfit_after: dict = field(default_factory=dict)
    rms_before: float = np.nan
    rms_after: float = np.nan
    signature: dict | None = None


def _window_means(r: np.ndarray, w_s: float, dt_s: float, min_windows: int) -> tuple[np.ndarray | None, int]:
    """(means of r over consecutive windows of w_s, or None if fewer than min_windows fit; the window in samples)."""
    W = max(2, int(round(w_s / dt_s)))
    n = len(r) // W
    return (r[:n * W].reshape(n, W).mean(axis=1), W) if n >= min_windows else (None, W)


def misfit(r: np.ndarray, dt_s: float) -> dict:
    """The white-noise test of a residual: chi-squared of window means against the sample-to-sample noise, per WINDOWS_S."""
    sigma2 = 0.5 * np.var(np.diff(r))
    out = {"noise_rms": float(np.sqrt(sigma2)), "windows": {}}
    ps = []
    for w_s in WINDOWS_S:
        means, W = _window_means(r, w_s, dt_s, 4)
        if means is None:
            continue
        n = len(means)
        chi2 = float(np.sum((means - means.mean()) ** 2) / (sigma2 / W))
        p = float(stats.chi2.sf(chi2, n - 1))
        out["windows"][f"{w_s:.0f}s"] = {"chi2_per_dof": chi2 / (n - 1), "dof": n - 1, "p": p}
        ps.append(p)
    out["p"] = float(min(1.0, min(ps) * len(ps))) if ps else 1.0
    return out


def _autocorrelation_sum(X: np.ndarray, h: int) -> np.ndarray:
    """Sum of the lag 1..h autocorrelations of each column of X (J, n), in time order."""
    X = X - X.mean(axis=0)
    den = np.maximum(np.einsum("ij,ij->j", X, X), 1e-300)
    return sum(np.einsum("ij,ij->j", X[k:], X[:-k]) for k in range(1, h + 1)) / den


def interval_null(B: np.ndarray, M: int, h: int, draws: int = LB_DRAWS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(mean, sd) per sensor of _autocorrelation_sum for white data after the projection off B (J M, rank):
    the projection alone makes neighbouring residuals anticorrelated (rho1 about -0.25 on a 6 h pass)."""
    rng = np.random.default_rng(seed)
    E = _project(B, rng.standard_normal((B.shape[0], draws))) if B.shape[1] else rng.standard_normal((B.shape[0], draws))
    J = B.shape[0] // M
    S = np.array([_autocorrelation_sum(E.reshape(J, M, draws)[:, m, :], h) for m in range(M)])
    return S.mean(axis=1), S.std(axis=1)


def interval_misfit(r: np.ndarray, t_s: np.ndarray, null: tuple[float, float], h: int) -> dict:
    """The white-noise test of one sensor's interval residuals (their noise is not known a priori): the sum of
    the lag 1..h autocorrelations in time order against its spread for white data after the same
    projection (null: mean, sd); one-sided, since a slow misfit makes neighbours alike. With its
    signature: lag-1 autocorrelation, the largest interval, when in the pass."""
    x = np.asarray(r, float) - np.mean(r)
    J = len(x)
    den = float(x @ x)
    if J < 10 or den <= 0 or not null[1] > 0:
        return {"p": 1.0, "intervals": J}
    a = float(_autocorrelation_sum(x[:, None], h)[0])
    z = (a - null[0]) / null[1]
    i = int(np.argmax(np.abs(x)))
    share = np.array([float(np.sum(q ** 2)) for q in np.array_split(x, 4)])
    return {"p": float(stats.norm.sf(z)), "z": float(z), "autocorrelation_sum": a, "lags": h, "intervals": J,
            "lag1_autocorrelation": float(x[1:] @ x[:-1] / den), "rms_m_s2": float(np.sqrt(den / J)),
            "largest_interval_at_s": float(t_s[i]), "largest_residual_m_s2": float(x[i]),
            "quarters_share": (share / max(share.sum(), 1e-300)).round(3).tolist()}


def signature(r: np.ndarray, t_s: np.ndarray, sun: np.ndarray, spin_rad_s: float) -> dict:
    """What an unexplained residual looks like: spectrum peak, per-revolution content, when, Allan slope."""
    import allantools

    dt = float(np.median(np.diff(t_s)))
    x = r - r.mean()
    f = np.fft.rfftfreq(len(x), dt)
    P = np.abs(np.fft.rfft(x)) ** 2
    keep = f > 1.0 / (t_s[-1] - t_s[0] + dt) * 2  # above the pass's own trend
    k = int(np.argmax(np.where(keep, P, 0.0)))
    f_spin = spin_rad_s / (2 * np.pi)
    out = {"spectrum_peak_period_s": float(1.0 / f[k]) if f[k] > 0 else None,
           "spectrum_peak_per_revolution": float(f[k] / f_spin) if f_spin > 0 else None}
    ph = np.isfinite(sun)
    if ph.sum() > 10:
        for h in (1, 2):
            A = np.column_stack([np.cos(h * sun[ph]), np.sin(h * sun[ph]), np.ones(ph.sum())])
            c, *_ = np.linalg.lstsq(A, r[ph], rcond=None)
            fit = A @ c
            out[f"per_revolution_{h}_amplitude"] = float(np.hypot(c[0], c[1]))
            out[f"per_revolution_{h}_r2"] = float(1 - np.var(r[ph] - fit) / max(np.var(r[ph]), 1e-300))
    q = np.array_split(np.arange(len(x)), 4)
    share = np.array([np.sum(x[i] ** 2) for i in q])
    means, W = _window_means(x, 60.0, dt, 1)
    means = np.zeros(1) if means is None else means
    out["when"] = {"largest_minute_at_s": float(t_s[0] + (int(np.argmax(np.abs(means))) + 0.5) * W * dt),
                   "quarters_share": (share / max(share.sum(), 1e-300)).round(3).tolist()}
    taus = np.logspace(np.log10(ALLAN_TAUS_S[0]), np.log10(min(ALLAN_TAUS_S[1], 0.1 * len(x) * dt)), 15)
    tau, adev, _err, _n = allantools.oadev(x, rate=1.0 / dt, data_type="freq", taus=taus)
    good = adev > 0
    # The slope at the longest taus (the upper third): white noise dominates the short ones
    lt, la = np.log(tau[good]), np.log(adev[good])
    long = lt >= lt[0] + 2 * (lt[-1] - lt[0]) / 3 if good.sum() else good[good]
    slope = float(np.polyfit(lt[long], la[long], 1)[0]) if long.sum() >= 3 else np.nan
    out["allan"] = {"tau_s": tau.tolist(), "adev": adev.tolist(), "slope": slope,
                    "slope_all_taus": float(np.polyfit(lt, la, 1)[0]) if good.sum() >= 3 else None}
    walk = walk_evidence(r, dt)
    out["random_walk"] = walk
    if walk["replicated"]:
        out["random_walk_density_per_sqrt_s"] = walk["density_per_sqrt_s"]
    return out


def walk_evidence(r: np.ndarray, dt_s: float) -> dict:
    """Whether a residual wanders like a random walk the filter follows only in part, and the walk's density.

    The filter's states take a walk's slowest part (the innovations are a walk high-passed, so the
    Allan slope of the innovations stays near -0.5 to 0 and does not show it); what a walk leaves is
    a slow misfit throughout the pass, where a deterministic misfit is often confined to one
    part. So: the white-noise test (misfit) fails on each half alone (p < WALK_HALF_P), and the
    density comes from the excess variance of the differences of successive window means,
    var = 2 sigma^2 / W + (2/3) q^2 W for a walk of density q, at the window that gives most."""
    half = len(r) // 2
    ps = [misfit(h - h.mean(), dt_s)["p"] for h in (r[:half], r[half:])]
    sigma2 = 0.5 * np.var(np.diff(r))
    q2 = 0.0
    for w_s in WALK_WINDOWS_S:
        means, W = _window_means(r, w_s, dt_s, 8)
        if means is None:
            continue
        q2 = max(q2, (np.var(np.diff(means)) - 2 * sigma2 / W) / (2.0 / 3.0 * W * dt_s))
    return {"halves_p": ps, "replicated": bool(max(ps) < WALK_HALF_P and q2 > 0),
            "density_per_sqrt_s": float(np.sqrt(max(q2, 0.0)))}


@dataclass
class TraceResult:
    """The tracer over every channel."""

    channels: list[ChannelTrace]
    candidates: int
    threshold_p: float
    dt_s: float

    @property
    def found(self) -> list[dict]:
        """Every finding, strongest first."""
        return sorted([f for c in self.channels for f in c.found], key=lambda f: -abs(f["z"]))

    @property
    def unexplained(self) -> list[dict]:
        """The channels whose residual stays significant, with their signatures."""
        return [{"channel": c.channel, "target": c.target, "misfit": c.misfit_after, "signature": c.signature}
                for c in self.channels if c.signature is not None]


def _select(y: np.ndarray, N: np.ndarray, D: np.ndarray, names: list[str], thr: float, max_terms: int,
            halves: tuple[np.ndarray, np.ndarray]) -> tuple[list[tuple[int, float, float, float, dict, float]], list, np.ndarray]:
    """Forward selection on y given the nuisance N from the candidates D (K, Q): per term chosen
    (index, coefficient, z, plain t, halves' z, rms drop fraction); the rounds' five best; the residual."""
    chosen, tried, out = [], [], []
    Nc = N
    r = _project(N, y)
    for _round in range(max_terms):
        Dp = _project(Nc, D)
        good = np.ptp(Dp, axis=0) > 1e-9 * np.maximum(np.ptp(D, axis=0), 1e-300)
        good[chosen] = False
        if not good.any():
            break
        b, t, z = _zscores(r, np.where(good[None, :], Dp, 0.0))
        z = np.where(good, z, 0.0)
        order = np.argsort(-np.abs(z))
        p = 2 * stats.norm.sf(np.abs(z))
        tried.append([{"signal": names[k], "z": float(z[k]), "t_white": float(t[k]), "p": float(p[k])}
                      for k in order[:5]])
        k = int(order[0])
        if p[k] >= thr:
            break
        hz = {}
        for key, rows in zip(("first", "second"), halves):
            _bh, _th, zh = _zscores(_project(Nc[rows], y[rows]), _project(Nc[rows], D[rows, k:k + 1]))
            hz[key] = float(zh[0])
        replicated = all(np.sign(v) == np.sign(z[k]) and abs(v) > HALF_Z for v in hz.values())
        tried[-1][0].update(halves_z=hz, replicated=replicated)
        if not replicated:
            break
        chosen.append(k)
        Nc = np.column_stack([Nc, D[:, k]])
        r_new = _project(Nc, y)
        out.append((k, float(b[k]), float(z[k]), float(t[k]), hz, float(1 - r_new.std() / r.std())))
        r = r_new
    return out, tried, r


def _rate_jacobians(ivs: list, body: Body, fit) -> np.ndarray:
    """(J, M, 3) each interval's mean readings' change per rad/s about each tank axis, at the joint fit's
    c.m. and rate correction, times (1 + the sensor's scale error) as the joint fit has it."""
    from ...interval_method import cm_rate

    S, R = body.stack("direction"), body.stack("position_m")
    scale = (1.0 + fit.coefficients[:, list(fit.keys).index("scale")]) if "scale" in fit.keys else np.ones(len(S))
    out = []
    for iv in ivs:
        d = fit.cm_at(float(np.linalg.norm(iv.fit.mean_rate())))
        H = cm_rate.jacobian(S, R, d, iv.fit.rates(iv.t_s), iv.fit.rate_dots(iv.t_s), -fit.gyro_bias_rad_s)
        out.append(H[:, :3] * scale[:, None])
    return np.array(out)


def _block_shift_spread(r: np.ndarray, D: np.ndarray, b: np.ndarray) -> np.ndarray:
    """_shift_spread for stacked data: r (J, M), candidates D (J, M, K), shifted along the intervals
    (every sensor alike) by each whole number of intervals between the bounds."""
    J = r.shape[0]
    lo, hi = int(SHIFT_FRACTION[0] * J), int(SHIFT_FRACTION[1] * J)
    return _spread(r, D, b, np.arange(lo, max(hi, lo + 1)))


def _finding(ch: str, tg: str, signal: str, coef: float, z: float, t: float, hz: dict, drop: float,
             thr: float, path: str) -> dict:
    """A tracer finding as JSON: the term, its physical reading, the evidence."""
    term = fx.traced.name(tg, signal)
    s = fx.traced.parse(term)[1]
    return {"channel": ch, "target": tg, "signal": signal, "term": term, "meaning": s.meaning, "family": s.family,
            "operator": s.operator, "lag_s": s.lag_s, "coefficient": coef, "unit": fx.get(term).unit, "z": z,
            "t_white": t, "p": float(2 * stats.norm.sf(abs(z))), "threshold_p": thr, "halves_z": hz,
            "rms_drop_fraction": drop, "path": path,
            "reading": f"{ch}'s {'bias' if tg == 'accel' else 'output'} follows {s.meaning}"}


def trace(run: EkfRun, rec: Recording, alpha: float = ALPHA, max_terms: int = MAX_TERMS) -> TraceResult:
    """Trace every channel's residual (the EKF run of the model to test) to the dictionary's signals."""
    body = run.body
    res = residuals(run)
    rows, sig = signal_context(rec, body, res)
    model_terms = tuple(tm for tm in run.model.layout.accel_terms)
    dicts = {tg: dictionary_values(tg, rows, sig, body) for tg in ("accel", "gyro")}
    C = len(res.channels)
    Q = max(len(v[0]) for v in dicts.values())
    thr = alpha / (Q * (C + 1))  # the channels and the torque loop
    dt = float(np.median(np.diff(res.t_s)))
    spin = float(np.median(np.linalg.norm(res.rate_rad_s, axis=1)))
    out = []
    left = np.full(res.y.shape, np.nan)  # each channel's residual after what was found
    for j, (ch, tg) in enumerate(zip(res.channels, res.targets)):
        jj = j if tg == "accel" else j - body.n_accel
        ok = np.isfinite(res.y[:, j])
        names, V = dicts[tg]
        D, y = V[ok, jj, :], res.y[ok, j]
        N = nuisance(tg, jj, rows[ok], {k: (v[ok] if np.ndim(v) else v) for k, v in sig.items()}, body, model_terms)
        ctr = ChannelTrace(ch, tg)
        r0 = _project(N, y)
        ctr.rms_before, ctr.misfit_before = float(r0.std()), misfit(r0, dt)
        half = len(y) // 2
        sel, ctr.tried, r = _select(y, N, D, names, thr, max_terms, (np.arange(half), np.arange(half, len(y))))
        ctr.found = [_finding(ch, tg, names[k], b, z, t, hz, drop, thr, "ekf-innovations")
                     for k, b, z, t, hz, drop in sel]
        ctr.rms_after, ctr.misfit_after = float(r.std()), misfit(r, dt)
        left[ok, j] = r
        if ctr.misfit_after["p"] < MISFIT_P:
            ctr.signature = signature(r, res.t_s[ok], sig["sun"][ok], spin)
        out.append(ctr)
    _shared(out, left, targets=res.targets, dt_s=dt)
    return TraceResult(out, Q, thr, dt)


def _shared(channels: list[ChannelTrace], left: np.ndarray, targets: tuple[str, ...], dt_s: float) -> None:
    """Mark in each unexplained channel's signature how its slow residual goes with the other sensors'
    of its kind (the correlation of SHARED_WINDOW_S means): a bias walk is one sensor's, so a wander
    shared with another sensor (as a c.m. or rate misfit is, on a pair) is not proposed as a walk."""
    for j, c in enumerate(channels):
        if c.signature is None:
            continue
        same = [k for k in range(len(channels)) if k != j and targets[k] == targets[j]]
        cor = {}
        for k in same:
            ok = np.isfinite(left[:, j]) & np.isfinite(left[:, k])
            a, _w = _window_means(left[ok, j], SHARED_WINDOW_S, dt_s, 8)
            b, _w = _window_means(left[ok, k], SHARED_WINDOW_S, dt_s, 8)
            if a is not None:
                cor[channels[k].channel] = float(np.corrcoef(a, b)[0, 1])
        c.signature["slow_correlation"] = cor
        walk = c.signature.get("random_walk")
        if walk and cor and max(abs(v) for v in cor.values()) >= WALK_SHARED:
            other = max(cor, key=lambda k: abs(cor[k]))
            walk.update(replicated=False, shared_with=other)
            c.signature.pop("random_walk_density_per_sqrt_s", None)


def trace_intervals(ivs: list, sols: list, fit, body: Body, alpha: float = ALPHA,
                    max_terms: int = MAX_TERMS, model_terms: tuple[str, ...] = ()) -> TraceResult:
    """Trace the batch residuals (interval means after the joint Eq. 20 fit `fit`) to the dictionary's
    interval signals, jointly over the accelerometers: a candidate is one signal on one sensor, and
    what the joint fit (its c.m., rate and every sensor's terms: fit.basis) or the model's other terms
    (the tilts) could absorb is projected out first, so that an effect on one sensor that the fit
    spread over the others through the c.m. is traced back to its sensor. Halves: even and odd intervals."""
    from ...interval_method import effect_regressors as er

    names = [s.name for s in fx.traced.dictionary("accel", tuple(body.accel_names))
             if s.family in INTERVAL_FAMILIES and er.has_interval_regressor(fx.traced.name("accel", s.name))]
    V = np.stack([er.regressor(fx.traced.name("accel", n), ivs, sols, body, fit) for n in names], axis=2)
    finite = np.all(np.isfinite(V), axis=(0, 1))
    names, V = [n for n, f in zip(names, finite) if f], V[:, :, finite]
    J, M = fit.residuals_m_s2.shape
    Q = len(names)
    carried = [er.regressor(t, ivs, sols, body, fit) for t in model_terms
               if t in fx.REGISTRY or fx.traced.is_traced(t)]
    carried = [c for c in carried if c is not None and c.shape == (J, M) and np.all(np.isfinite(c))]

    def stacked(X: np.ndarray, m: int) -> np.ndarray:
        """A per-sensor column (J,) on sensor m, as a stacked j-major data vector (J M,)."""
        out = np.zeros((J, M))
        out[:, m] = X
        return out.ravel()

    B = fit.basis if fit.basis is not None else np.zeros((J * M, 0))
    extra = [stacked(c[:, m], m) for c in carried for m in range(M)]
    if extra:
        E = _project(B, np.column_stack(extra)) if B.shape[1] else np.column_stack(extra)
        U, sv, _ = np.linalg.svd(E, full_matrices=False)
        B = np.column_stack([B, U[:, sv > 1e-9 * max(sv.max(), 1e-300)]])
    y = fit.residuals_m_s2.ravel()
    sensor_of = np.tile(np.arange(M), J)
    interval_of = np.repeat(np.arange(J), M)
    cols = [stacked(V[:, m, q], m) for m in range(M) for q in range(Q)]
    labels = [(m, q) for m in range(M) for q in range(Q)]
    # A gyro error reaches every accelerometer through Eq. 18's rate correction: its column is the
    # readings' change with the rate about that gyro axis (cm_rate.jacobian at the fit's c.m. and
    # rate) times the signal, as the joint fit's extra_gyro would carry it.
    gnames = [s.name for s in fx.traced.dictionary("gyro") if s.family in INTERVAL_FAMILIES
              and er.has_interval_regressor(fx.traced.name("gyro", s.name))]
    G = np.stack([er.regressor(fx.traced.name("gyro", n), ivs, sols, body, fit) for n in gnames], axis=2) \
        if gnames else np.zeros((J, 3, 0))
    gfin = np.all(np.isfinite(G), axis=(0, 1))
    gnames, G = [n for n, f in zip(gnames, gfin) if f], G[:, :, gfin]
    if gnames:
        Hs = _rate_jacobians(ivs, body, fit)  # (J, M, 3)
        for a in range(3):
            for q in range(len(gnames)):
                cols.append((-Hs[:, :, a] * G[:, a, q][:, None]).ravel())
                labels.append((M + a, Q + q))
    allnames = names + gnames
    thr = alpha / (len(labels))
    C = np.column_stack(cols)  # (J M, candidates)
    B0 = B
    r = r0 = _project(B, y)
    rms0 = [float(r[sensor_of == m].std()) for m in range(M)]
    chosen, tried, found = [], [], []
    channels = list(body.accel_names) + list(body.gyro.names)
    for _round in range(max_terms):
        Cp = _project(B, C)
        nrm = np.sqrt(np.einsum("ij,ij->j", Cp, Cp))
        good = nrm > 1e-9 * np.maximum(np.sqrt(np.einsum("ij,ij->j", C, C)), 1e-300)
        good[chosen] = False
        if not good.any():
            break
        dof = max(J * M - B.shape[1], 1)
        sigma = float(np.sqrt(r @ r / dof))
        b = np.where(good, (Cp.T @ r) / np.where(good, nrm, 1.0) ** 2, 0.0)
        spread = _block_shift_spread(r.reshape(J, M), Cp.reshape(J, M, -1), b)
        z = np.where(good, (Cp.T @ r) / np.maximum(spread, sigma * nrm), 0.0)
        order = np.argsort(-np.abs(z))
        p = 2 * stats.norm.sf(np.abs(z))
        tried.append([{"signal": allnames[labels[k][1]], "channel": channels[labels[k][0]], "z": float(z[k]),
                       "p": float(p[k])} for k in order[:5]])
        k = int(order[0])
        if p[k] >= thr:
            break
        hz, hb = {}, {}
        # the shift calibration's inflation of the white-noise sigma, carried to the halves
        kappa = max(abs((Cp[:, k] @ r) / z[k]) / (sigma * nrm[k]), 1.0) if z[k] else 1.0
        for key, half in (("even", interval_of % 2 == 0), ("odd", interval_of % 2 == 1),
                          ("first", interval_of < J // 2), ("second", interval_of >= J // 2)):
            c, rr = Cp[half, k], r[half]
            cc = max(float(c @ c), 1e-300)
            hz[key] = float((c @ rr) / (sigma * np.sqrt(cc)))
            hb[key] = (float(c @ rr) / cc, kappa * sigma / np.sqrt(cc))
        (b1, s1), (b2, s2) = hb["first"], hb["second"]
        hz["first_vs_second"] = float((b1 - b2) / np.hypot(s1, s2))
        # Beyond HALF_Z on the even and the odd intervals; on the first and the second half of the
        # pass the same sign and the same coefficient within CONSISTENT_Z (a drift or a slow
        # signal fitted to a random walk turns or changes size with it; an effect keeps both).
        replicated = (all(np.sign(hz[h]) == np.sign(z[k]) and abs(hz[h]) > HALF_Z for h in ("even", "odd"))
                      and all(np.sign(hz[h]) == np.sign(z[k]) for h in ("first", "second"))
                      and abs(hz["first_vs_second"]) < CONSISTENT_Z)
        tried[-1][0].update(halves_z=hz, replicated=replicated)
        if not replicated:
            break
        chosen.append(k)
        u = Cp[:, k] / nrm[k]
        B = np.column_stack([B, u])
        r_new = r - u * (u @ r)
        m, q = labels[k]
        drop = 1 - r_new.std() / r.std() if m >= M else 1 - r_new[sensor_of == m].std() / r[sensor_of == m].std()
        found.append((m, q, float(b[k]), float(z[k]), hz, float(drop)))
        r = r_new
    out = []
    t_mid = np.array([0.5 * (iv.t0_s + iv.t1_s) for iv in ivs])
    h = int(min(LB_LAGS, max(J // 10, 1)))
    null0 = interval_null(B0, M, h)
    null1 = interval_null(B, M, h) if B.shape[1] > B0.shape[1] else null0
    for m, ch in enumerate(channels):
        tg = "accel" if m < M else "gyro"
        ctr = ChannelTrace(ch, tg, rms_before=rms0[m] if m < M else np.nan,
                           rms_after=float(r[sensor_of == m].std()) if m < M else np.nan)
        if m < M:
            ctr.misfit_before = interval_misfit(r0[sensor_of == m], t_mid, (null0[0][m], null0[1][m]), h)
            ctr.misfit_after = interval_misfit(r[sensor_of == m], t_mid, (null1[0][m], null1[1][m]), h)
            if ctr.misfit_after["p"] < MISFIT_P / M:
                ctr.signature = {k: v for k, v in ctr.misfit_after.items() if k != "p"}
        ctr.found = [_finding(ch, tg, allnames[q], bq, zq, zq, hz, drop, thr, "batch-intervals")
                     for mm, q, bq, zq, hz, drop in found if mm == m]
        ctr.tried = tried if m == 0 else []
        out.append(ctr)
    return TraceResult(out, len(allnames), thr, float(np.median(np.diff([0.5 * (iv.t0_s + iv.t1_s) for iv in ivs]))) if J > 1 else np.nan)
