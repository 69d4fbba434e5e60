"""The fixed-interval smoother over the EKF, in bounded memory: Rauch-Tung-Striebel's result,
computed in the modified Bryson-Frazier form (Bierman 1977), which needs no inverse:

    after the update at k (relative to x_k|k):      x_k|N = x_k|k - P_k|k lam_k,  P_k|N = P_k|k - P_k|k Lam_k P_k|k
    before each scalar update (h, K = P h / S, y):  lam <- (I - K h^T)^T lam - h y / S
                                                   Lam <- (I - K h^T)^T Lam (I - K h^T) + h h^T / S
    back through the prediction to k - 1:           lam <- Phi^T lam,  Lam <- Phi^T Lam Phi

On the EKF's linearisation it is the RTS smoother (tests/test_ekf_smoother.py checks it against
filterpy's rts_smoother); per step it costs a few O(n^2) rank-one updates where RTS solves and
multiplies n x n matrices, and it needs x and P only where it writes an output.

The backward pass needs every scalar update's h, P h, innovation and S: 2 x 9 x 54 numbers per
1/3 s step, 2.2 GB for a 26 h pass. So the forward pass records only the filter kernel's inputs
(the block means, ~0.3 kB a step: Calls) and the filter's state at the start of each segment
(~10 min of telemetry) and wherever replay set it afresh; the backward pass, segment by segment
from the last, re-runs the kernel from that state keeping its updates (~40 MB), while a second
thread smooths the segment after it back, keeping the smoothed state at the output rate (~1 Hz).
The re-run is the same compiled code on the same inputs, so it reproduces the forward pass
exactly; no telemetry is read again.

A restart after a long gap is a transition whose rate and torque rows are zero (they start
afresh from the gyros), so the smoothed motion does not cross it while the calibration does;
the inertia acquisition likewise for the inertia and torque. Where the filter's gain was partial
(switch-on, manoeuvres: the gyros move only some states) the smoother restarts from the filter,
as RTS through a suboptimal gain would otherwise return a covariance larger than the filter's.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
from numba import njit

from ..spec.model_file import StateLayout
from . import filter as kf

SEGMENT_S = 600.0  # telemetry per checkpoint: the backward pass holds one segment's steps


@dataclass
class Smoothed:
    """The smoothed trace at the filter's output times: t (K,), x (K, n), sigma (K, n)."""

    t: np.ndarray
    x: np.ndarray
    sigma: np.ndarray
    P_first: np.ndarray  # (n, n) smoothed covariance of the first step (calibration over the whole pass)
    x_first: np.ndarray  # (n,)


class Start(NamedTuple):
    """The filter's state where a call starts afresh: x, P, the last update's time (s), the counters."""

    x: np.ndarray
    P: np.ndarray
    t_last: float
    stats: np.ndarray


@dataclass
class Call:
    """One filter.run_span call of the forward pass: its inputs, and where the state was set
    before it (a segment's start, a restart, an inertia acquisition), that state (Start)."""

    frames: kf.Frames
    ix: kf.Index
    geo: kf.Geometry
    tm: kf.Terms
    tu: kf.Tuning
    reset: np.ndarray  # (n,) bool: the states set afresh just before it
    start: Start | None
    segment: bool  # the first call of a segment (start is then set)


@dataclass
class Calls:
    """The forward pass's kernel calls, in order, with the state kept every segment_s of telemetry."""

    segment_s: float = field(default_factory=lambda: SEGMENT_S)
    calls: list = field(default_factory=list)
    _seg_t0: float = -np.inf

    def add(self, frames: kf.Frames, ix: kf.Index, geo: kf.Geometry, tm: kf.Terms, tu: kf.Tuning, x: np.ndarray,
            P: np.ndarray, t_last: float, stats: np.ndarray, reset: np.ndarray | None) -> None:
        """Record a call about to be made from state (x, P, t_last, stats); reset: the rows just set afresh."""
        segment = frames.t_s[0] - self._seg_t0 >= self.segment_s
        if segment:
            self._seg_t0 = frames.t_s[0]
        start = Start(x.copy(), P.copy(), t_last, stats.copy()) if segment or reset is not None else None
        self.calls.append(Call(frames, ix, geo, tm, tu, np.zeros(len(x), np.bool_) if reset is None else reset,
                               start, segment))

    def segments(self) -> list[list[Call]]:
        """The calls cut where a segment starts (each begins with a kept state)."""
        segs: list[list[Call]] = []
        for c in self.calls:
            if c.segment:
                segs.append([])
            segs[-1].append(c)
        return segs


def rerun(segment: list[Call], n: int) -> list[tuple[Call, kf.Store, np.ndarray]]:
    """Run the kernel over a segment's calls again from its kept state, keeping what each step did
    (with the partial-gain steps, filter.partial_steps)."""
    out = []
    x = P = stats = None
    t_last = np.nan
    for c in segment:
        if c.start is not None:
            x, P, t_last, stats = c.start.x.copy(), c.start.P.copy(), c.start.t_last, c.start.stats.copy()
        N, m = c.frames.accel.shape
        consider = kf.partial_steps(c.frames)
        keep = (c.frames.emit > 0) | consider
        keep[0] = True
        st = kf.Store.sized(n, m, keep)
        _done, _written, t_last = kf.run_span(x, P, c.frames, c.ix, c.geo, c.tm, c.tu, t_last, stats,
                                              kf.Output.for_frames(c.frames, n), st)
        out.append((c, st, consider))
    return out


@njit(cache=True, nogil=True)
def backward_piece(st, consider, reset_first, i_rate, lam, Lam, out_steps, out_x, out_sig, x_first, P_first):
    """Smooth one piece's updates (filter.Store st) last to first, carrying (lam, Lam) in place.

    On entry (lam, Lam) belong to the step after the piece's last (zero at the end of the pass),
    after its update; on return to the step before the piece's first. The smoothed state and
    sigma go to out_x, out_sig at out_steps (ascending), the smoothed x and P of the piece's first
    step to x_first, P_first. reset_first (n,) marks the states set afresh at the first step;
    consider (N,) the partial-gain steps, where the smoothed value is the filtered one.
    """
    N = st.D.shape[0]
    n = lam.shape[0]
    r = i_rate
    v = np.empty(n)
    support = np.empty(n, np.int64)
    k_out = out_steps.shape[0] - 1
    for k in range(N - 1, -1, -1):
        row = st.keep[k]
        if consider[k]:
            lam[:] = 0.0
            Lam[:] = 0.0
        if (k_out >= 0 and out_steps[k_out] == k) or k == 0:
            xf, Pf = st.xf[row], st.Pf[row]
            W = Lam @ Pf
            if k_out >= 0 and out_steps[k_out] == k:
                out_x[k_out] = xf - Pf @ lam
                for i in range(n):
                    q = Pf[i, i]
                    for j in range(n):
                        q -= Pf[i, j] * W[j, i]
                    out_sig[k_out, i] = np.sqrt(max(q, 0.0))
                k_out -= 1
            if k == 0:
                x_first[:] = xf - Pf @ lam
                P_first[:] = Pf - Pf @ W
                P_first[:] = 0.5 * (P_first + P_first.T)
        if consider[k]:
            if k > 0 and consider[k - 1]:
                continue  # the step before restarts from the filter too: nothing of this one reaches it
            _from_filter(st.xp[row], st.Pp[row], st.xf[row], st.Pf[row], lam, Lam)
        else:
            for s in range(st.h.shape[1] - 1, -1, -1):  # the scalar updates, last applied first
                S = st.S[k, s]
                if S == 0.0:
                    continue
                _before_update(st.h[k, s], st.u[k, s], st.y[k, s], S, lam, Lam, v, support)
        # Back through the prediction, Phi = (I + D) Z: D in the rate rows, Z zeroes what was set afresh.
        D = st.D[k]
        l0, l1, l2 = lam[r], lam[r + 1], lam[r + 2]
        for j in range(n):
            lam[j] += D[0, j] * l0 + D[1, j] * l1 + D[2, j] * l2
        G = np.ascontiguousarray(Lam[r:r + 3, :]) + 0.5 * np.ascontiguousarray(Lam[r:r + 3, r:r + 3]) @ D
        for i in range(n):  # Lam + D^T G + G^T D = (I + D)^T Lam (I + D), paired so that it stays symmetric
            d0, d1, d2, g0, g1, g2 = D[0, i], D[1, i], D[2, i], G[0, i], G[1, i], G[2, i]
            for j in range(n):
                Lam[i, j] += ((d0 * G[0, j] + g0 * D[0, j]) + (d1 * G[1, j] + g1 * D[1, j])
                              + (d2 * G[2, j] + g2 * D[2, j]))
        if k == 0:
            for i in range(n):
                if reset_first[i]:
                    lam[i] = 0.0
                    Lam[i, :] = 0.0
                    Lam[:, i] = 0.0


@njit(cache=True, nogil=True)
def _before_update(h, u, y, S, lam, Lam, v, support):
    """(lam, Lam) from after one scalar update (h, u = P h, innovation y, S) to before it, in place."""
    n = lam.shape[0]
    nz = 0
    for j in range(n):
        if h[j] != 0.0:
            support[nz] = j
            nz += 1
    c = (u @ lam + y) / S
    for q in range(nz):
        lam[support[q]] -= h[support[q]] * c
    # Lam - h v^T - v h^T + (K^T Lam K + 1/S) h h^T with v = Lam K, K = u / S: row by row, the rows
    # on h's support whole, the others on its columns only.
    v[:] = Lam @ u
    v /= S
    cc = (u @ v) / S + 1.0 / S
    for i in range(n):
        hi = h[i]
        vi = v[i]
        if hi != 0.0:
            for j in range(n):
                Lam[i, j] += -hi * v[j] - vi * h[j] + cc * (hi * h[j])
        else:
            for q in range(nz):
                Lam[i, support[q]] -= vi * h[support[q]]


@njit(cache=True, nogil=True)
def _from_filter(xp, Pp, xf, Pf, lam, Lam):
    """(lam, Lam) before a step's updates such that the smoothed value there is the filtered one:
    lam = -Pp^-1 (xf - xp), Lam = Pp^-1 (Pp - Pf) Pp^-1, solved on Pp scaled to unit diagonal
    (the variances span 1e-16..1e-4)."""
    n = lam.shape[0]
    s = np.sqrt(np.maximum(np.diag(Pp), 1e-300))
    Pn = Pp / np.outer(s, s)
    sc = s.reshape(-1, 1)
    lam[:] = -np.linalg.solve(Pn, ((xf - xp) / s).reshape(-1, 1))[:, 0] / s
    A = np.eye(n) - np.linalg.solve(Pn, Pf / sc) / sc  # Pp^-1 (Pp - Pf)
    L = np.linalg.solve(Pn, np.ascontiguousarray(A.T) / sc) / sc  # Pp^-1 A^T = (A Pp^-1)^T
    Lam[:] = 0.5 * (L + L.T)


def smooth(calls: Calls | None, layout: StateLayout, x_last: np.ndarray, P_last: np.ndarray,
           progress: Callable[[float], None] | None = None) -> Smoothed:
    """Smooth a finished forward pass from its recorded kernel calls, given its final state (x, P)."""
    n = layout.n
    i_rate = layout.index("rate_rad_s")
    lam, Lam = np.zeros(n), np.zeros((n, n))  # after the last update of the pass: the smoother is the filter
    parts = []
    x_first, P_first = x_last.copy(), P_last.copy()
    segs = calls.segments() if calls is not None else []
    with ThreadPoolExecutor(max_workers=1) as pool:  # the next segment's re-run beside this one's smoothing
        ahead = pool.submit(rerun, segs[-1], n) if segs else None
        for j in range(len(segs) - 1, -1, -1):
            if progress:
                progress((len(segs) - 1 - j) / len(segs))
            done = ahead.result()
            ahead = pool.submit(rerun, segs[j - 1], n) if j > 0 else None
            for c, st, consider in reversed(done):
                out = np.flatnonzero(c.frames.emit).astype(np.int64)
                out_x, out_sig = np.zeros((len(out), n)), np.zeros((len(out), n))
                backward_piece(st, consider, c.reset, i_rate, lam, Lam, out, out_x, out_sig, x_first, P_first)
                parts.append((c.frames.t_s[out], out_x, out_sig))
            del done
    if progress:
        progress(1.0)
    parts.reverse()
    if not parts:
        return Smoothed(np.zeros(0), np.zeros((0, n)), np.zeros((0, n)), P_first, x_first)
    return Smoothed(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                    np.concatenate([p[2] for p in parts]), P_first, x_first)
