"""The residual tracer's statistics, shared by its evidence paths (paths/innovations.py, paths/interval_signals.py).

A residual is regressed on the dictionary's signals (dictionary.py), not on a list of effects:

1. Nuisance. What the model already carries is projected out first, so that a signal is tested
   for what it adds.
2. Selection, forward and sparse, ranked by evidence given each other (select). For each
   candidate d and the residual r, t = d.r / (sigma |d|). Innovations of a model that lacks
   something are not white, and slow regressors correlate with slow noise by chance; so each t is
   calibrated by its own spread under circular shifts of the candidate against the residual (all
   shifts between a tenth and nine tenths of the pass, from one FFT: the null distribution keeps
   both series' autocorrelation and only breaks their alignment): z = t / sd_shift(t)
   (zscores). The best candidate counts if its two-sided p is below alpha / (candidates x
   channels) (Bonferroni) and it replicates on each half of the pass alone (same sign, |z| >
   HALF_Z). Then it joins the nuisance and the next round starts, up to MAX_TERMS per channel.
3. Never silent. A channel whose residual (after what was found) still fails the white-noise test
   at p < MISFIT_P (misfit: the chi-squared of window means against the noise the
   sample-to-sample differences show, at WINDOWS_S; Bonferroni over the windows) is
   `unexplained`, with its signature: spectrum peak, once- and twice-per-revolution amplitude,
   when in the pass, and the Allan deviation's slope (allan.py): about -0.5 for white residue,
   0 for flicker, +0.5 for a random walk. The slope of the innovations does not show a walk the
   filter's states partly follow (they are a walk high-passed), so the walk test is
   walk_evidence: the misfit on each half alone. A channel that passes it gets a proposal
   (process noise on that sensor's bias, with the density from the window means), tested like
   any model change (verify.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ... import effects as fx
from .allan import overlapping_adev

MAX_TERMS = 2  # per channel
HALF_Z = 2.0
CONSISTENT_Z = 3.0  # the halves' coefficients may differ by this many of their (shift-calibrated) sigmas
MISFIT_P = 1e-3
WINDOWS_S = (60.0, 600.0)
SHIFT_FRACTION = (0.1, 0.9)
N_SHIFTS = 400
WALK_HALF_P = 0.01  # a random walk: the white-noise test fails on each half of the pass alone at this p
WALK_WINDOWS_S = (60.0, 200.0, 600.0)  # windows for a walk's density
SHARED_WINDOW_S = 200.0
WALK_SHARED = 0.5  # a wander sharing a quarter of its slow variance with another sensor is not one sensor's walk
ALLAN_TAUS_S = (10.0, 2000.0)


def project(N: np.ndarray, A: np.ndarray) -> np.ndarray:
    """A minus its least-squares fit on the columns of N."""
    coef, *_ = np.linalg.lstsq(N, A, rcond=None)
    return A - N @ coef


def shift_spread(r: np.ndarray, D: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """Per column d of D, the spread (std) of d.r' over circular shifts of d between the SHIFT_FRACTION
    bounds (N_SHIFTS of them at most), r' = r - b d: the residual with the candidate's own fit taken
    off (under the null it is r; under the alternative the effect itself would otherwise widen its own null)."""
    K = len(r)
    lo, hi = int(SHIFT_FRACTION[0] * K), int(SHIFT_FRACTION[1] * K)
    idx = np.linspace(lo, hi, min(N_SHIFTS, max(hi - lo, 1))).astype(int)
    return spread(r[:, None], D[:, None, :], b, idx)


def spread(r: np.ndarray, D: np.ndarray, b: np.ndarray | None, shifts: np.ndarray) -> np.ndarray:
    """The spread over the given circular shifts (along axis 0, every column of r alike) of
    sum d[k] r'[k + s] for each candidate of D (K, M, Q) against r (K, M), r' = r - b d."""
    K = r.shape[0]
    fr = np.fft.rfft(r, n=K, axis=0)
    fd = np.fft.rfft(D, n=K, axis=0)
    cc = np.fft.irfft(np.einsum("fmk,fm->fk", np.conj(fd), fr), n=K, axis=0)  # cc[s] = sum d[k] r[k + s]
    if b is not None:
        cc = cc - b[None, :] * np.fft.irfft(np.einsum("fmk,fmk->fk", np.conj(fd), fd), n=K, axis=0)
    return cc[shifts].std(axis=0)


def zscores(r: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coefficients, plain t, calibrated z) of r on each column of D alone (both already projected)."""
    dd = np.einsum("ij,ij->j", D, D)
    ok = dd > 0
    dr = D.T @ r
    b = np.where(ok, dr / np.where(ok, dd, 1.0), 0.0)
    sigma = r.std()
    t = np.where(ok, dr / (sigma * np.sqrt(np.where(ok, dd, 1.0))), 0.0)
    spread = shift_spread(r, D, b)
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


def window_means(r: np.ndarray, w_s: float, dt_s: float, min_windows: int) -> tuple[np.ndarray | None, int]:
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
        means, W = window_means(r, w_s, dt_s, 4)
        if means is None:
            continue
        n = len(means)
        chi2 = float(np.sum((means - means.mean()) ** 2) / (sigma2 / W))
        p = float(stats.chi2.sf(chi2, n - 1))
        out["windows"][f"{w_s:.0f}s"] = {"chi2_per_dof": chi2 / (n - 1), "dof": n - 1, "p": p}
        ps.append(p)
    out["p"] = float(min(1.0, min(ps) * len(ps))) if ps else 1.0
    return out


def signature(r: np.ndarray, t_s: np.ndarray, sun: np.ndarray, spin_rad_s: float) -> dict:
    """What an unexplained residual looks like: spectrum peak, per-revolution content, when, Allan slope."""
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
    means, W = window_means(x, 60.0, dt, 1)
    means = np.zeros(1) if means is None else means
    out["when"] = {"largest_minute_at_s": float(t_s[0] + (int(np.argmax(np.abs(means))) + 0.5) * W * dt),
                   "quarters_share": (share / max(share.sum(), 1e-300)).round(3).tolist()}
    taus = np.logspace(np.log10(ALLAN_TAUS_S[0]), np.log10(min(ALLAN_TAUS_S[1], 0.1 * len(x) * dt)), 15)
    tau, adev, _n = overlapping_adev(x, dt, taus)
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
        means, W = window_means(r, w_s, dt_s, 8)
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


def select(y: np.ndarray, N: np.ndarray, D: np.ndarray, names: list[str], thr: float, max_terms: int,
            halves: tuple[np.ndarray, np.ndarray]) -> tuple[list[tuple[int, float, float, float, dict, float]], list, np.ndarray]:
    """Forward selection on y given the nuisance N from the candidates D (K, Q): per term chosen
    (index, coefficient, z, plain t, halves' z, rms drop fraction); the rounds' five best; the residual."""
    chosen, tried, out = [], [], []
    Nc = N
    r = project(N, y)
    for _round in range(max_terms):
        Dp = project(Nc, D)
        good = np.ptp(Dp, axis=0) > 1e-9 * np.maximum(np.ptp(D, axis=0), 1e-300)
        good[chosen] = False
        if not good.any():
            break
        b, t, z = zscores(r, np.where(good[None, :], Dp, 0.0))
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
            _bh, _th, zh = zscores(project(Nc[rows], y[rows]), project(Nc[rows], D[rows, k:k + 1]))
            hz[key] = float(zh[0])
        replicated = all(np.sign(v) == np.sign(z[k]) and abs(v) > HALF_Z for v in hz.values())
        tried[-1][0].update(halves_z=hz, replicated=replicated)
        if not replicated:
            break
        chosen.append(k)
        Nc = np.column_stack([Nc, D[:, k]])
        r_new = project(Nc, y)
        out.append((k, float(b[k]), float(z[k]), float(t[k]), hz, float(1 - r_new.std() / r.std())))
        r = r_new
    return out, tried, r


def finding(ch: str, tg: str, signal: str, coef: float, z: float, t: float, hz: dict, drop: float,
             thr: float, path: str) -> dict:
    """A tracer finding as JSON: the term, its physical reading, the evidence."""
    term = fx.traced.name(tg, signal)
    s = fx.traced.parse(term)[1]
    return {"channel": ch, "target": tg, "signal": signal, "term": term, "meaning": s.meaning, "family": s.family,
            "operator": s.operator, "lag_s": s.lag_s, "coefficient": coef, "unit": fx.get(term).unit, "z": z,
            "t_white": t, "p": float(2 * stats.norm.sf(abs(z))), "threshold_p": thr, "halves_z": hz,
            "rms_drop_fraction": drop, "path": path,
            "reading": f"{ch}'s {'bias' if tg == 'accel' else 'output'} follows {s.meaning}"}
