"""Evidence path "batch-intervals-signals": the batch intervals' residuals against the dictionary's signals.

The interval means after the registry's findings (the joint Eq. 20 fit) are traced jointly over
the sensors (trace_intervals): a candidate is one signal on one sensor, and what the joint fit
could absorb is projected out first, so that an effect on one sensor that the fit spread over the
others through the c.m. is traced back to its sensor. Each sensor's interval residuals get their
own white-noise test (interval_misfit: their autocorrelation in time order against that of white
data after the same projection). The statistics are tracer.py's.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from .... import effects as fx
from ....config.body import Body
from ....interval_method import effect_regressors as er
from ....interval_method import cm_rate
from ....spec.model_file import load_model
from .. import dictionary
from ..evidence import ALPHA, Evidence, PassContext
from ..tracer import (CONSISTENT_Z, HALF_Z, MAX_TERMS, MISFIT_P, SHIFT_FRACTION, ChannelTrace, TraceResult, finding,
                      project, spread)

LB_LAGS = 5  # the interval residuals' white-noise test: autocorrelations up to this lag
LB_DRAWS = 400  # white draws for that test's null


def _autocorrelation_sum(X: np.ndarray, h: int) -> np.ndarray:
    """Sum of the lag 1..h autocorrelations of each column of X (J, n), in time order."""
    X = X - X.mean(axis=0)
    den = np.maximum(np.einsum("ij,ij->j", X, X), 1e-300)
    return sum(np.einsum("ij,ij->j", X[k:], X[:-k]) for k in range(1, h + 1)) / den


def interval_null(B: np.ndarray, M: int, h: int, draws: int = LB_DRAWS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(mean, sd) per sensor of _autocorrelation_sum for white data after the projection off B (J M, rank):
    the projection alone makes neighbouring residuals anticorrelated (rho1 about -0.25 on a 6 h pass)."""
    rng = np.random.default_rng(seed)
    E = project(B, rng.standard_normal((B.shape[0], draws))) if B.shape[1] else rng.standard_normal((B.shape[0], draws))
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


def _rate_jacobians(ivs: list, body: Body, fit) -> np.ndarray:
    """(J, M, 3) each interval's mean readings' change per rad/s about each tank axis, at the joint fit's
    c.m. and rate correction, times (1 + the sensor's scale error) as the joint fit has it."""
    S, R = body.stack("direction"), body.stack("position_m")
    scale = (1.0 + fit.coefficients[:, list(fit.keys).index("scale")]) if "scale" in fit.keys else np.ones(len(S))
    out = []
    for iv in ivs:
        d = fit.cm_at(float(np.linalg.norm(iv.fit.mean_rate())))
        H = cm_rate.jacobian(S, R, d, iv.fit.rates(iv.t_s), iv.fit.rate_dots(iv.t_s), -fit.gyro_bias_rad_s)
        out.append(H[:, :3] * scale[:, None])
    return np.array(out)


def _block_shift_spread(r: np.ndarray, D: np.ndarray, b: np.ndarray) -> np.ndarray:
    """shift_spread for stacked data: r (J, M), candidates D (J, M, K), shifted along the intervals
    (every sensor alike) by each whole number of intervals between the bounds."""
    J = r.shape[0]
    lo, hi = int(SHIFT_FRACTION[0] * J), int(SHIFT_FRACTION[1] * J)
    return spread(r, D, b, np.arange(lo, max(hi, lo + 1)))


def trace_intervals(ivs: list, sols: list, fit, body: Body, alpha: float = ALPHA,
                    max_terms: int = MAX_TERMS, model_terms: tuple[str, ...] = ()) -> TraceResult:
    """Trace the batch residuals (interval means after the joint Eq. 20 fit `fit`) to the dictionary's
    interval signals, jointly over the accelerometers: a candidate is one signal on one sensor, and
    what the joint fit (its c.m., rate and every sensor's terms: fit.basis) or the model's other terms
    (the tilts) could absorb is projected out first, so that an effect on one sensor that the fit
    spread over the others through the c.m. is traced back to its sensor. Halves: even and odd intervals."""
    names = dictionary.signals("accel", tuple(body.accel_names), interval=True)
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
        E = project(B, np.column_stack(extra)) if B.shape[1] else np.column_stack(extra)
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
    gnames = dictionary.signals("gyro", tuple(body.accel_names), interval=True)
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
    r = r0 = project(B, y)
    rms0 = [float(r[sensor_of == m].std()) for m in range(M)]
    chosen, tried, found = [], [], []
    channels = list(body.accel_names) + list(body.gyro.names)
    for _round in range(max_terms):
        Cp = project(B, C)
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
        ctr.found = [finding(ch, tg, allnames[q], bq, zq, zq, hz, drop, thr, "batch-intervals")
                     for mm, q, bq, zq, hz, drop in found if mm == m]
        ctr.tried = tried if m == 0 else []
        out.append(ctr)
    return TraceResult(out, len(allnames), thr, float(np.median(np.diff([0.5 * (iv.t0_s + iv.t1_s) for iv in ivs]))) if J > 1 else np.nan)


class IntervalSignalsPath:
    """The dictionary's interval signals on the batch intervals' residuals after the registry's findings."""

    name, stage = "batch-intervals", "signals"

    def applies(self, p: PassContext) -> bool:
        """Wherever the pass has batch intervals and the EKF runs (the tracer's findings become EKF terms)."""
        return p.has_intervals and p.ekf

    def gather(self, p: PassContext, model=None) -> Evidence:
        """trace_intervals on the intervals the registry stage fitted (its joint fit after its findings)."""
        fm = load_model(p.batch[2], model)
        ivs, sols, fit = p.batch_fit
        p.say("tracer: the batch intervals' residuals against the signals")
        return Evidence(self.name, self.stage, trace_intervals(ivs, sols, fit, p.batch[2], p.alpha,
                                                                model_terms=fm.layout.accel_terms + fm.layout.state_terms))
