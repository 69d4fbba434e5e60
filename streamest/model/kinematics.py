"""The accelerometer measurement equation, Eq. 16, the one place it is written.

Sign convention: a reading is the component along the sensitive direction s of the *specific
force* at the seismic point (the Q-Flex convention: +1 g on a table with the input axis up), in
tank axes. In orbit, for a seismic point at R (tank axes) and the system c.m. at d_C,

    a_n = s^T [ sigma0 + {Omega'} r + {Omega}^2 r - d_C'' - 2 {Omega} d_C' ],   r = R - d_C    (16)

where sigma0 = F_ext / m is the specific force at the c.m. from non-gravitational forces (leak,
thrusters) and the last two terms act only while the c.m. moves in the body (liquid). The paper
writes the centrifugal output as a_cf = s^T {Omega}^2 (d_C - R) (Eq. 17), the opposite sign:
a_cf(paper) = -a_n(here) for pure spin.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def reading(s, R, cm, rate, rate_dot, sigma0, cm_dot, cm_ddot):
    """Eq. 16 for one accelerometer and one instant, m/s^2 (all vectors in tank axes)."""
    r0 = R[0] - cm[0]
    r1 = R[1] - cm[1]
    r2 = R[2] - cm[2]
    wr = rate[0] * r0 + rate[1] * r1 + rate[2] * r2
    ww = rate[0] * rate[0] + rate[1] * rate[1] + rate[2] * rate[2]
    # Omega' x r + Omega (Omega.r) - r |Omega|^2 - d'' - 2 Omega x d'
    f0 = sigma0[0] + rate_dot[1] * r2 - rate_dot[2] * r1 + rate[0] * wr - r0 * ww \
        - cm_ddot[0] - 2.0 * (rate[1] * cm_dot[2] - rate[2] * cm_dot[1])
    f1 = sigma0[1] + rate_dot[2] * r0 - rate_dot[0] * r2 + rate[1] * wr - r1 * ww \
        - cm_ddot[1] - 2.0 * (rate[2] * cm_dot[0] - rate[0] * cm_dot[2])
    f2 = sigma0[2] + rate_dot[0] * r1 - rate_dot[1] * r0 + rate[2] * wr - r2 * ww \
        - cm_ddot[2] - 2.0 * (rate[0] * cm_dot[1] - rate[1] * cm_dot[0])
    return s[0] * f0 + s[1] * f1 + s[2] * f2


@njit(cache=True, inline="always")
def cm_of_spin(cm0, shift, spin_sq, out):
    """The system c.m. with the liquid settled at a spin (Fig. 7's law), m, tank axes, in place:
    d_C = cm0 + shift |Omega|^2, spin_sq = |Omega|^2 ((rad/s)^2). The batch fit's c.m. curve, the
    EKF's c.m. where its state carries the shift, and the simulator's quasi-static c.m. (with the
    lagged |Omega|^2) all take it from here."""
    for i in range(3):
        out[i] = cm0[i] + shift[i] * spin_sq


def cm_of_spin_many(cm0: np.ndarray, shift: np.ndarray, spin_sq: np.ndarray) -> np.ndarray:
    """cm_of_spin at many instants: (N, 3) from spin_sq (N,), or (3,) from a scalar."""
    s = np.atleast_1d(np.asarray(spin_sq, float))
    out = np.empty((len(s), 3))
    c0, sh = np.asarray(cm0, float), np.asarray(shift, float)
    for k in range(len(s)):
        cm_of_spin(c0, sh, s[k], out[k])
    return out if np.ndim(spin_sq) else out[0]


@njit(cache=True, nogil=True)
def _readings(S, R, cm, rate, rate_dot, sigma0, cm_dot, cm_ddot, out):
    n = rate.shape[0]
    m = S.shape[0]
    for k in range(n):
        for j in range(m):
            out[k, j] = reading(S[j], R[j], cm[k], rate[k], rate_dot[k], sigma0[k], cm_dot[k],
                                cm_ddot[k])


def _rows(x, n: int) -> np.ndarray:
    """(n, 3) contiguous rows: x itself, or one vector repeated (None: zeros)."""
    if x is None:
        return np.zeros((n, 3))
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:  # filled, not broadcast: np.broadcast_to costs ~7 us a call, and the batch calls this 1e5 times
        out = np.empty((n, 3))
        out[:] = x
        return out
    return np.ascontiguousarray(x)


def readings(directions: np.ndarray, positions_m: np.ndarray, cm_m: np.ndarray,
             rate_rad_s: np.ndarray, rate_dot_rad_s2: np.ndarray, sigma0_m_s2=None,
             cm_dot_m_s=None, cm_ddot_m_s2=None) -> np.ndarray:
    """Eq. 16 for many accelerometers (M, 3) at many instants (N, 3): readings (N, M), m/s^2."""
    rate = np.atleast_2d(np.asarray(rate_rad_s, float))
    n = rate.shape[0]
    out = np.empty((n, len(directions)))
    _readings(np.ascontiguousarray(directions, dtype=float), np.ascontiguousarray(positions_m, dtype=float),
              _rows(cm_m, n), np.ascontiguousarray(rate), _rows(rate_dot_rad_s2, n), _rows(sigma0_m_s2, n),
              _rows(cm_dot_m_s, n), _rows(cm_ddot_m_s2, n), out)
    return out


def specific_force(positions_m: np.ndarray, cm_m: np.ndarray, rate_rad_s: np.ndarray,
                   rate_dot_rad_s2: np.ndarray, sigma0_m_s2=None, cm_dot_m_s=None,
                   cm_ddot_m_s2=None) -> np.ndarray:
    """The full specific-force vector of Eq. 16 at each point, (N, M, 3), m/s^2, tank axes."""
    eye = np.eye(3)
    cols = [readings(np.broadcast_to(eye[i], np.shape(positions_m)), positions_m, cm_m, rate_rad_s,
                     rate_dot_rad_s2, sigma0_m_s2, cm_dot_m_s, cm_ddot_m_s2) for i in range(3)]
    return np.stack(cols, axis=-1)
