"""The Rauch-Tung-Striebel (fixed-interval) smoother over the EKF, in bounded memory.

    C_k  = P_k|k Phi_k+1^T P_k+1|k^-1
    x_k|N = x_k|k + C_k (x_k+1|N - x_k+1|k)
    P_k|N = P_k|k + C_k (P_k+1|N - P_k+1|k) C_k^T

The RTS recursion needs every step's filtered and predicted covariance: 2 x 23 kB per 1/3 s
step, 13 GB for a 26 h pass. So the forward pass keeps only a checkpoint of the filter at the
start of each segment (~10 min of telemetry); the backward pass, segment by segment from the
last, re-runs the filter from that segment's checkpoint keeping its steps (~80 MB), smooths them,
and keeps the smoothed state at the output rate (~1 Hz). The re-run is the same compiled code on
the same chunks, so it reproduces the forward pass exactly; the cost is a second forward pass.

A restart after a long gap is a transition whose rate and torque rows are zero (they start
afresh from the gyros), so the smoothed motion does not cross it while the calibration does;
the inertia acquisition likewise for the inertia and torque.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
from numba import njit

if TYPE_CHECKING:
    from ..telemetry.mcap_io import Recording
    from .replay import EkfRun

SEGMENT_S = 600.0  # telemetry per checkpoint: the backward pass holds one segment's steps


@dataclass
class Smoothed:
    """The smoothed trace at the filter's output times: t (K,), x (K, n), sigma (K, n)."""

    t: np.ndarray
    x: np.ndarray
    sigma: np.ndarray
    P_first: np.ndarray  # (n, n) smoothed covariance of the first step (calibration over the whole pass)
    x_first: np.ndarray  # (n,)


def checkpoint(run: "EkfRun") -> "EkfRun":
    """A copy of the filter's state between spans, without its traces."""
    c = copy.copy(run)
    c.trace_t, c.trace_x, c.trace_sig, c.trace_stats = [], [], [], []
    c.x, c.P, c.stats = run.x.copy(), run.P.copy(), run.stats.copy()
    c.blocks = run.blocks.copy()
    c.acquisition = copy.deepcopy(run.acquisition)
    c.store = None
    return c


@njit(cache=True)
def _backward(xp, Pp, xf, Pf, D, reset, consider, i_rate, xs_next, Ps_next, xp_next, Pp_next, D_next,
              reset_next, has_next, out_steps, out_x, out_sig):
    """RTS over one segment's steps, last to first; returns the smoothed (x, P) of its first step.

    reset (N, n) marks the states that a step sets afresh (restart, inertia acquisition);
    consider (N,) the steps whose gyro updates moved only some states (switch-on, manoeuvres):
    the RTS recursion assumes the filter's gains optimal, and through such steps it can return
    a covariance larger than the filter's, so there the smoother restarts from the filter. The step
    after the segment (the next segment's first) comes in as *_next; has_next is False for the
    last segment of the pass.
    """
    N, n = xf.shape
    xs = xf[N - 1].copy()
    Ps = Pf[N - 1].copy()
    if has_next and not consider[N - 1]:
        xs, Ps = _rts_step(xf[N - 1], Pf[N - 1], xp_next, Pp_next, D_next, reset_next, i_rate, xs_next, Ps_next)
    k_out = out_steps.shape[0] - 1
    if k_out >= 0 and out_steps[k_out] == N - 1:
        out_x[k_out] = xs
        for i in range(n):
            out_sig[k_out, i] = np.sqrt(max(Ps[i, i], 0.0))
        k_out -= 1
    for k in range(N - 2, -1, -1):
        if consider[k]:
            xs, Ps = xf[k].copy(), Pf[k].copy()
        else:
            xs, Ps = _rts_step(xf[k], Pf[k], xp[k + 1], Pp[k + 1], D[k + 1], reset[k + 1], i_rate, xs, Ps)
        if k_out >= 0 and out_steps[k_out] == k:
            out_x[k_out] = xs
            for i in range(n):
                out_sig[k_out, i] = np.sqrt(max(Ps[i, i], 0.0))
            k_out -= 1
    return xs, Ps


@njit(cache=True)
def _rts_step(xf, Pf, xp1, Pp1, D1, reset1, i_rate, xs1, Ps1):
    """One RTS step from k+1 back to k."""
    n = xf.shape[0]
    # Phi P_k|k with Phi = (I + D) Z: Z zeroes the rows of the states set afresh (reset1), then the
    # prediction's I + D (rate rows) acts on what is left.
    PhiP = Pf.copy()
    for i in range(n):
        if reset1[i]:
            PhiP[i, :] = 0.0
    PhiP[i_rate:i_rate + 3, :] += D1 @ PhiP
    # C^T = Pp^-1 Phi Pf, solved on the covariance scaled to unit diagonal (variances span 1e-16..1e-4).
    s = np.sqrt(np.maximum(np.diag(Pp1), 1e-300))
    Pn = Pp1 / np.outer(s, s)
    Ct = np.linalg.solve(Pn, PhiP / s.reshape(-1, 1)) / s.reshape(-1, 1)
    C = Ct.T
    xs = xf + C @ (xs1 - xp1)
    Ps = Pf + C @ (Ps1 - Pp1) @ Ct
    Ps = 0.5 * (Ps + Ps.T)
    return xs, Ps


def smooth(run: "EkfRun", rec: "Recording", segments: list, progress: Callable[[float], None] | None = None
           ) -> Smoothed:
    """Smooth a finished forward run: segments are (checkpoint, chunk indices) in time order."""
    from .replay import finish, run_span

    L = run.model.layout
    n = L.n
    i_rate = L.index("rate_rad_s")
    nxt = None  # (xs, Ps, xp, Pp, D, restart) of the step after the current segment
    parts = []
    x_first, P_first = run.x.copy(), run.P.copy()
    for j, (ck, chunks) in enumerate(reversed(segments)):
        if progress:
            progress(j / len(segments))
        r = checkpoint(ck)
        r.store = []
        for _i, span in rec.chunk_spans(chunk_indices=chunks):
            if len(span.frames):
                run_span(r, span)
        if j == 0:  # the last segment: the forward pass ended with the held-back tail
            finish(r)
        if not r.store:
            continue
        cat = {k: np.concatenate([p[k] for p in r.store]) for k in ("t", "xp", "Pp", "xf", "Pf", "D", "consider")}
        reset = np.zeros((len(cat["t"]), n), np.bool_)
        offs = np.cumsum([0] + [len(p["t"]) for p in r.store])
        out_steps = np.concatenate([p["out"] + o for p, o in zip(r.store, offs[:-1])]).astype(np.int64)
        for p, o in zip(r.store, offs[:-1]):
            if p["reset"] is not None:
                reset[o] = p["reset"]
        out_x = np.zeros((len(out_steps), n))
        out_sig = np.zeros((len(out_steps), n))
        has_next = nxt is not None
        if not has_next:
            nxt = (np.zeros(n), np.zeros((n, n)), np.zeros(n), np.eye(n), np.zeros((3, n)), np.zeros(n, np.bool_))
        xs0, Ps0 = _backward(cat["xp"], cat["Pp"], cat["xf"], cat["Pf"], cat["D"], reset, cat["consider"], i_rate,
                             nxt[0], nxt[1], nxt[2], nxt[3], nxt[4], nxt[5], has_next, out_steps, out_x, out_sig)
        nxt = (xs0, Ps0, cat["xp"][0], cat["Pp"][0], cat["D"][0], reset[0].copy())
        x_first, P_first = xs0, Ps0
        parts.append((cat["t"][out_steps], out_x, out_sig))
        del cat, r
    if progress:
        progress(1.0)
    parts.reverse()
    if not parts:
        return Smoothed(np.zeros(0), np.zeros((0, n)), np.zeros((0, n)), P_first, x_first)
    return Smoothed(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                    np.concatenate([p[2] for p in parts]), P_first, x_first)
