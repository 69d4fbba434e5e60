"""The EKF step, compiled: predict through Euler's equations, then sequential scalar updates of
the gyros and accelerometers with a chi-squared innovation gate, in Joseph form.

One call runs a span of frames (no Python per frame); the state and covariance carry over from
span to span. The equations, as filterpy writes them (tests/test_ekf_filter.py checks the two
agree step for step):

    predict:  x = f(x),  P = F P F^T + Q                  (F = I + dt dOmega'/dx in the rate rows)
    update:   y = z - h(x),  S = H P H^T + R,  K = P H^T / S,  x = x + K y,
              P = (I - K H) P (I - K H)^T + K R K^T      (Joseph form; scalar measurements)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from typing import NamedTuple

from ..parts import Parts
from . import models
from .models import Geometry, Index, Terms

__all__ = ["Frames", "Tuning", "Output", "Store", "Geometry", "Index", "Terms", "run_span", "predict", "update_scalar",
           "partial_steps", "STATS", "OUT", "counters", "out_counters", "GYRO_SLOT", "ACCEL_SLOT"]

# The filter's per-sensor counters, one row each (stats (len(STATS), M + 3): the body's sensor order,
# the accelerometers then the gyros). The kernel indexes them by the constants below, everything
# else by name (counters()).
STATS = Parts((
    ("accepted", 1, "updates accepted"),
    ("rejected", 1, "updates rejected by the gate"),
    ("nis_sum", 1, "sum of the accepted updates' normalised innovation squared"),
    ("rejected_run", 1, "the current run of consecutive rejections"),
    ("withheld", 1, "updates not offered to the filter (saturated, missing, switch-on, manoeuvre)"),
    ("sq_sum", 1, "sum of the accepted updates' squared innovations"),
    ("signed_sum", 1, "sum of the accepted updates' signed innovations"),
    ("rejected_sq_sum", 1, "sum of the rejected updates' squared innovations"),
), "Counters")
ACCEPTED, REJECTED, NIS_SUM, REJECTED_RUN, WITHHELD, SQ_SUM, SIGNED_SUM, REJECTED_SQ_SUM = (
    STATS.start(n) for n in ("accepted", "rejected", "nis_sum", "rejected_run", "withheld", "sq_sum", "signed_sum",
                             "rejected_sq_sum"))
# The cumulative counters an output sample keeps (Output.stats (K, len(OUT), M + 3)).
OUT = Parts(((n, 1, STATS.parts[STATS.start(n)].doc) for n in ("accepted", "rejected", "nis_sum", "signed_sum")),
            "OutCounters")
OUT_STATS = np.array([STATS.start(n) for n in OUT.names], np.int64)
# Store's scalar-measurement slots, in the order the kernel applies them: the gyros, then the accelerometers.
GYRO_SLOT, ACCEL_SLOT = 0, 3


def new_counters(sensors: int) -> np.ndarray:
    """Zeroed counters (len(STATS), sensors) for M + 3 sensors."""
    return np.zeros((STATS.width, sensors))


def counters(stats: np.ndarray):
    """The filter's counters (len(STATS), sensors) by name: counters(run.stats).rejected."""
    return STATS.view(stats, axis=0, squeeze=True)


def out_counters(stats: np.ndarray):
    """An output trace's cumulative counters (K, len(OUT), sensors) by name: out_counters(st).accepted (K, sensors)."""
    return OUT.view(stats, axis=1, squeeze=True)


class Frames(NamedTuple):
    """A span's updates (block means), N of them: times (s), accelerometers (N, M) m/s^2 after Eq. 1
    and gyros (N, 3) rad/s with their usable masks, the linear terms' regressors X_lin (N, M, K),
    the manoeuvre boost and switch-on freeze flags, which updates emit an output sample, and the
    per-update model inputs (N, models.INPUTS + 3 T): rotor [h, h', w, w'], the known torque drift
    (N m/s), then the telemetry torque terms' g."""

    t_s: np.ndarray
    accel: np.ndarray
    accel_ok: np.ndarray
    gyro: np.ndarray
    gyro_ok: np.ndarray
    X_lin: np.ndarray
    boost: np.ndarray
    freeze: np.ndarray
    emit: np.ndarray
    inputs: np.ndarray


class Tuning(NamedTuple):
    """Process noise densities squared (n,), added during boosts (q_boost), the states a gyro may
    move through a boost or a switch-on (boost_gain, 0/1), the measurement variances of one update
    (accelerometers (M,), gyros (3,)), the chi-squared gate and the nominal update interval, s."""

    q_var: np.ndarray
    q_boost: np.ndarray
    boost_gain: np.ndarray
    r_accel: np.ndarray
    r_gyro: np.ndarray
    gate: float
    dt_nominal: float


class Output(NamedTuple):
    """Output samples written where Frames.emit: time, state, sigma, the cumulative counters OUT."""

    t: np.ndarray
    x: np.ndarray
    sig: np.ndarray
    stats: np.ndarray

    @classmethod
    def sized(cls, samples: int, n: int, sensors: int) -> "Output":
        """Room for `samples` output samples of a state of n with `sensors` counter columns (M + 3)."""
        return cls(np.zeros(samples), np.zeros((samples, n)), np.zeros((samples, n)), np.zeros((samples, OUT.width, sensors)))

    @classmethod
    def for_frames(cls, fr: "Frames", n: int) -> "Output":
        """Room for every sample a span's frames emit, and one more."""
        return cls.sized(int(np.count_nonzero(fr.emit)) + 1, n, fr.accel.shape[1] + 3)

    def written(self, k: int) -> "Output":
        """The first k samples (what run_span wrote)."""
        return Output(self.t[:k], self.x[:k], self.sig[:k], self.stats[:k])


class Store(NamedTuple):
    """For the smoother (0 rows: not stored), per update f of the span: D (N, 3, n), the rate rows
    of Phi - I of its prediction; per scalar measurement s in the order applied (slots GYRO_SLOT +
    a for the gyros, then ACCEL_SLOT + k for the accelerometers), its h (N, 3 + M, n), u = P h (N, 3 + M, n),
    innovation y (N, 3 + M) and S (N, 3 + M), S = 0 where it was not applied; and where keep[f] >= 0, in row keep[f], the
    predicted and filtered x and P (the output samples, the partial-gain steps, the first)."""

    keep: np.ndarray
    xp: np.ndarray
    Pp: np.ndarray
    xf: np.ndarray
    Pf: np.ndarray
    D: np.ndarray
    h: np.ndarray
    u: np.ndarray
    y: np.ndarray
    S: np.ndarray

    @classmethod
    def none(cls, n: int, m: int) -> "Store":
        """Nothing kept (the forward pass)."""
        return cls.sized(n, m, np.zeros(0, np.bool_))

    @classmethod
    def sized(cls, n: int, m: int, keep: np.ndarray) -> "Store":
        """Room for len(keep) updates of a state of n with m accelerometers, x and P where keep (bool)."""
        N, nk = len(keep), int(np.count_nonzero(keep))
        rows = np.where(keep, np.cumsum(keep) - 1, -1).astype(np.int64)
        return cls(rows, np.empty((nk, n)), np.empty((nk, n, n)), np.empty((nk, n)), np.empty((nk, n, n)),
                   np.empty((N, 3, n)), np.empty((N, ACCEL_SLOT + m, n)), np.empty((N, ACCEL_SLOT + m, n)),
                   np.zeros((N, ACCEL_SLOT + m)), np.zeros((N, ACCEL_SLOT + m)))


def partial_steps(fr: Frames) -> np.ndarray:
    """(N,) bool: the updates whose gyro gain is partial (boost or switch-on freeze), as run_span applies it."""
    return (fr.boost > 0) | (fr.freeze > 0)


RATIO_MIN = 0.05  # A/C and B/C are held in the physical domain (below, J is near singular)
MAX_REJECTED = 30  # consecutive gated updates of one sensor (10 s of 1/3 s means) before the gate yields


@njit(cache=True, nogil=True)
def transition_rows(A, dt, i_rate):
    """A (3, n) = d Omega'/dx becomes in place E, the rate rows of F - I over dt, to second order."""
    n = A.shape[1]
    Arr = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            Arr[i, k] = A[i, i_rate + k] * dt
    E = A * dt
    for i in range(3):
        for j in range(n):
            A[i, j] = E[i, j] + 0.5 * (Arr[i, 0] * E[0, j] + Arr[i, 1] * E[1, j] + Arr[i, 2] * E[2, j])


@njit(cache=True, nogil=True)
def predict(x, P, dt, q_var, ix, geo, tm, inputs, A):
    """x <- f(x), P <- F P F^T + Q (in place); A is scratch (3, n), E (the rate rows of F - I) on return.

    inputs: one update's model inputs (Frames.inputs row: rotor, known torque drift, torque terms)."""
    n = x.shape[0]
    r = ix.rate
    models.rate_dot_jacobian(x, ix, geo, tm, inputs, A)
    xn = np.empty(n)
    models.propagate(x, dt, ix, geo, tm, inputs, xn)
    x[:] = xn
    # F = I + E with E nonzero only in the three rate rows: F P F^T = P + E P + (E P)^T + E P E^T.
    # E to second order, E = A dt + (A_rr dt)(A dt)/2, still in the rate rows only.
    transition_rows(A, dt, r)
    EP = A @ P  # (3, n): the rate rows of E P
    EPE = EP @ A.T  # (3, 3)
    for i in range(3):
        for j in range(n):
            P[r + i, j] += EP[i, j]
    for i in range(3):
        for j in range(n):
            P[j, r + i] += EP[i, j]
    for i in range(3):
        for k in range(3):
            P[r + i, r + k] += EPE[i, k]
    for i in range(n):
        P[i, i] += q_var[i] * dt


@njit(cache=True, nogil=True)
def update_scalar(x, P, h, z_pred, z, r_var, gate, gain_mask=None, u_out=None):
    """One scalar measurement: returns (accepted, normalised innovation squared).

    gain_mask (n,) of 0/1 zeroes the gain of states that this measurement must not move (a
    Schmidt "consider" update); the Joseph form keeps P right for any gain. u_out (n,), if given,
    is the scratch that receives u = P h (the smoother's record of the update).
    """
    n = x.shape[0]
    if u_out is None:
        u = P @ h
    else:  # the kernel's own scratch: no allocation per update
        u = u_out
        np.dot(P, h, u)
    S = h @ u + r_var
    y = z - z_pred
    nis = y * y / S
    if nis > gate:
        return False, nis
    K = u / S
    if gain_mask is not None:
        K = K * gain_mask
    for i in range(n):
        x[i] += K[i] * y
    # Joseph form, expanded for a scalar: P - K u^T - u K^T + (h P h^T + R) K K^T.
    for i in range(n):
        for j in range(n):
            P[i, j] += -K[i] * u[j] - u[i] * K[j] + S * K[i] * K[j]
    return True, nis


@njit(cache=True, nogil=True)
def _count(stats, k, ok, nis, y):
    """Book one update of sensor k: accepted (with its NIS, squared and signed innovation) or rejected
    (with its squared innovation), and the rejection run."""
    if ok:
        stats[ACCEPTED, k] += 1
        stats[NIS_SUM, k] += nis
        stats[SQ_SUM, k] += y * y
        stats[SIGNED_SUM, k] += y
        stats[REJECTED_RUN, k] = 0
    else:
        stats[REJECTED, k] += 1
        stats[REJECTED_RUN, k] += 1
        stats[REJECTED_SQ_SUM, k] += y * y


@njit(cache=True, nogil=True)
def _record(st, f, s, h, u, y, r_var):
    """Keep scalar measurement s of update f for the smoother: h, u = P h, the innovation y and S = h u + R."""
    st.h[f, s] = h
    st.u[f, s] = u
    st.y[f, s] = y
    st.S[f, s] = h @ u + r_var


@njit(cache=True, nogil=True)
def hold_physical(x, i_ratio):
    """Hold a = A/C, b = B/C where a rigid body's moments can be: a, b >= RATIO_MIN and the triangle
    inequalities A + B >= C, |A - B| <= C (a + b >= 1, |a - b| <= 1), by the nearest such point."""
    a, b = x[i_ratio], x[i_ratio + 1]
    if a + b < 1.0:  # onto the line a + b = 1
        d = 0.5 * (1.0 - a - b)
        a, b = a + d, b + d
    if a - b > 1.0:
        d = 0.5 * (a - b - 1.0)
        a, b = a - d, b + d
    elif b - a > 1.0:
        d = 0.5 * (b - a - 1.0)
        a, b = a + d, b - d
    x[i_ratio] = max(a, RATIO_MIN)
    x[i_ratio + 1] = max(b, RATIO_MIN)


@njit(cache=True, nogil=True)
def run_span(x, P, fr, ix, geo, tm, tu, t_last, stats, out, st):
    """Filter the updates of a span (Frames fr); returns (updates done, samples written, t of the last).

    x, P carry over from span to span. Per update: predict up to it in steps of at most one
    nominal interval (gaps are predicted through), then the gyros and the accelerometers as
    scalar updates (models.gyro_measurement, models.accel_measurement). While fr.boost the
    process noise tu.q_boost is added (manoeuvres, slosh), and while boost or freeze (switch-on)
    the gyro updates move only the states where tu.boost_gain is 1. stats (len(STATS), M + 3):
    the counters of the STATS table (after MAX_REJECTED rejections in a row the gate lets the next
    one through, so that a filter that has lost track re-acquires instead of coasting away). An output sample (Output) is
    written after each update where fr.emit (the caller marks them by absolute block number, so
    the output does not depend on how the stream was cut into spans); st (Store) keeps what the
    smoother needs. Returns updates done = -1 - f when the state stops being finite at update f.
    """
    n = x.shape[0]
    N, M = fr.accel.shape
    A = np.empty((3, n))
    h = np.empty(n)
    u = np.empty(n)
    wd = np.empty(3)
    written = 0
    t_prev = t_last
    store = st.D.shape[0] > 0
    D = np.zeros((3, n))
    r = ix.rate
    for f in range(N):
        if store:
            D[:] = 0.0
        if not np.isnan(t_prev):
            gap = fr.t_s[f] - t_prev
            steps = max(1, int(np.ceil(gap / tu.dt_nominal - 1e-6)))
            step = gap / steps
            qs = tu.q_var + tu.q_boost * fr.boost[f]
            for _ in range(steps):
                predict(x, P, step, qs, ix, geo, tm, fr.inputs[f], A)
                if store:  # Phi <- (I + E) Phi, E (predict's A on return) in the rate rows only
                    D[:] = D + A + np.ascontiguousarray(A[:, r:r + 3]) @ D
        if store:
            st.D[f] = D
            st.y[f] = 0.0
            st.S[f] = 0.0
            if st.keep[f] >= 0:
                st.xp[st.keep[f]] = x
                st.Pp[st.keep[f]] = P
        t_prev = fr.t_s[f]
        for a in range(3):
            if not fr.gyro_ok[f, a]:
                continue
            zp = models.gyro_measurement(x, a, ix, geo, tm, h)
            k = M + a  # the counters' column: the accelerometers, then the gyros
            # Through a manoeuvre the gyros move only the states of boost_gain (rate, torque): the
            # liquid's transient must not teach the filter its inertia or the gyro bias.
            partial = fr.boost[f] > 0 or fr.freeze[f] > 0  # partial_steps
            ok, nis = update_scalar(x, P, h, zp, fr.gyro[f, a], tu.r_gyro[a],
                                    tu.gate if stats[REJECTED_RUN, k] < MAX_REJECTED else 1e300,
                                    tu.boost_gain if partial else None, u)
            _count(stats, k, ok, nis, fr.gyro[f, a] - zp)
            if store and ok and not partial:
                _record(st, f, GYRO_SLOT + a, h, u, fr.gyro[f, a] - zp, tu.r_gyro[a])
        models.rate_dot(x, ix, geo, tm, fr.inputs[f], wd)
        models.rate_dot_jacobian(x, ix, geo, tm, fr.inputs[f], A)
        for k in range(M):
            if not fr.accel_ok[f, k]:
                stats[WITHHELD, k] += 1  # saturated, missing, switch-on, manoeuvre
                continue
            zp = models.accel_measurement(x, k, ix, geo, tm, fr.X_lin[f], wd, A, h)
            ok, nis = update_scalar(x, P, h, zp, fr.accel[f, k], tu.r_accel[k],
                                    tu.gate if stats[REJECTED_RUN, k] < MAX_REJECTED else 1e300, None, u)
            _count(stats, k, ok, nis, fr.accel[f, k] - zp)
            if store and ok:
                _record(st, f, ACCEL_SLOT + k, h, u, fr.accel[f, k] - zp, tu.r_accel[k])
        if ix.ratio >= 0:  # a model that lacks an effect can push the ratios out of the physical domain
            hold_physical(x, ix.ratio)
        finite = True
        for i in range(n):
            if not np.isfinite(x[i]):
                finite = False
        if not finite:
            return -1 - f, written, t_prev
        # Keep P symmetric against round-off over 26 h (the updates mirror; the prediction may not).
        for i in range(n):
            for j in range(i + 1, n):
                v = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = v
                P[j, i] = v
        if store and st.keep[f] >= 0:
            st.xf[st.keep[f]] = x
            st.Pf[st.keep[f]] = P
        if fr.emit[f] and written < out.t.shape[0]:
            out.t[written] = fr.t_s[f]
            out.x[written] = x
            for i in range(n):
                out.sig[written, i] = np.sqrt(max(P[i, i], 0.0))
            for rr in range(OUT_STATS.shape[0]):
                for c in range(stats.shape[1]):
                    out.stats[written, rr, c] = stats[OUT_STATS[rr], c]
            written += 1
    return N, written, t_prev


def kernels_cached() -> bool:
    """Whether numba's cache holds the compiled filter kernel (else the first use compiles it, minutes)."""
    try:
        return Path(run_span._cache._cache_file._index_path).is_file()
    except AttributeError:  # another numba's cache layout: say nothing rather than guess
        return True
