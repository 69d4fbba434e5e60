"""Rigid body plus liquid, integrated by the implicit midpoint rule (compiled).

State x = [Omega (3, rad/s, tank axes), theta (rad), theta' (rad/s), w2 ((rad/s)^2)]:
- Euler's equations with the full tensor J (model.rigid_body, Eqs. 2-4 in tank axes), where the
  liquid's slosh is an internal rotor of inertia I_s about the unit axis u, restrained by a spring
  k and damper c: total momentum J Omega + I_s theta' u, rotor equation
  I_s (u.Omega' + theta'') = -k theta - c theta';
- nutation damping: a transverse torque -k_nd Q diag(A, B, 0) Q^T Omega, which makes the
  principal transverse rates decay as exp(-k_nd t) without changing the nutation frequency;
- w2, a first-order lag of |Omega|^2 that drives the liquid's quasi-static c.m. shift;
- torque effects of the rate (streamest/effects/, target torque, state-dependent): their
  compiled terms p g(Omega), evaluated inside the step as the EKF's process model evaluates them.

The implicit midpoint rule keeps the quadratic invariants of the torque-free rigid body
(energy and |H|^2) to round-off, and its phase error is (w dt)^2/12 (3e-7 at the nutation rate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..effects import compiled
from .attitude import propagate
from .rigid_body import euler_rate_dot

N_STATE = 6


@njit(cache=True, inline="always")
def nutation_damping(k, M, rate, out):
    """The liquid's nutation damping, -k M Omega with M = Q diag(A, B, 0) Q^T (inertia.damping_matrix),
    N m, in place: the simulator's integrator and the EKF's process model both take it from here."""
    for i in range(3):
        out[i] = -k * (M[i, 0] * rate[0] + M[i, 1] * rate[1] + M[i, 2] * rate[2])


@dataclass(frozen=True)
class DynamicsParams:
    """Numeric parameters of the integrator (the simulator derives them from its World: sim/liquid.py)."""

    J: np.ndarray
    Jb_inv: np.ndarray
    slosh_inertia: float
    slosh_k: float
    slosh_c: float
    slosh_axis: np.ndarray
    k_nd: float
    M_nd: np.ndarray
    cm_lag_s: float

    @classmethod
    def rigid_body(cls, J_kg_m2: np.ndarray) -> "DynamicsParams":
        """A rigid body J with nothing inside (no liquid, no nutation damping)."""
        J = np.asarray(J_kg_m2, float)
        return cls(J, np.linalg.inv(J), 0.0, 0.0, 0.0, np.array([0.0, 1.0, 0.0]), 0.0, np.zeros((3, 3)), 60.0)

    def rigid(self) -> "DynamicsParams":
        """The same body with the liquid frozen (no slosh, no nutation damping)."""
        return DynamicsParams(self.J, np.linalg.inv(self.J), 0.0, 0.0, 0.0, self.slosh_axis, 0.0,
                              self.M_nd, self.cm_lag_s)


@njit(cache=True, nogil=True)
def _rhs(x, tau, J, Jb_inv, Is, ks, cs, u, k_nd, M_nd, lag, tq_kind, tq_value, scratch, out):
    rate = x[0:3]
    t_tot, h, hd, wd = scratch[0], scratch[1], scratch[2], scratch[3]
    spring = ks * x[3] + cs * x[4]
    nutation_damping(k_nd, M_nd, rate, t_tot)
    for i in range(3):
        t_tot[i] += tau[i]
        h[i] = Is * x[4] * u[i]
        # The spring and damper act on the tank as -h' = u (k theta + c theta'); the rotor's
        # own u (u.Omega') inertia is what Jb = J - Is u u^T leaves out.
        hd[i] = -u[i] * spring
    if tq_kind.shape[0]:
        g = np.empty(3)
        dg = np.empty((3, 3))
        for t in range(tq_kind.shape[0]):
            compiled.torque_term(tq_kind[t], rate, g, dg)
            for i in range(3):
                t_tot[i] += tq_value[t] * g[i]
    # Jb Omega' = tau - h' - Omega x (J Omega + h): the gyroscopic term takes the total momentum.
    euler_rate_dot(J, Jb_inv, rate, t_tot, h, hd, wd)
    out[0] = wd[0]
    out[1] = wd[1]
    out[2] = wd[2]
    out[3] = x[4]
    if Is > 0.0:
        out[4] = -spring / Is - (u[0] * wd[0] + u[1] * wd[1] + u[2] * wd[2])
    else:
        out[4] = 0.0
    out[5] = (rate[0] ** 2 + rate[1] ** 2 + rate[2] ** 2 - x[5]) / lag


@njit(cache=True, nogil=True)
def integrate(x0, q0, dt, tau_mid, tau_node, J, Jb_inv, Is, ks, cs, u, k_nd, M_nd, lag, tq_kind, tq_value,
              out_x, out_xdot, out_q):
    """Integrate n steps; record state, its derivative and attitude at each node before stepping.

    tau_mid[k] is the external torque over step k (at t_k + dt/2), tau_node[k] at t_k. Returns
    the state and attitude at t_n.
    """
    n = tau_mid.shape[0]
    x = x0.copy()
    q = q0.copy()
    f = np.empty(N_STATE)
    x1 = np.empty(N_STATE)
    xm = np.empty(N_STATE)
    x_new = np.empty(N_STATE)
    q1 = np.empty(4)
    rate_mid = np.empty(3)
    scratch = np.empty((4, 3))
    for k in range(n):
        _rhs(x, tau_node[k], J, Jb_inv, Is, ks, cs, u, k_nd, M_nd, lag, tq_kind, tq_value, scratch, f)
        for i in range(N_STATE):
            out_x[k, i] = x[i]
            out_xdot[k, i] = f[i]
        for i in range(4):
            out_q[k, i] = q[i]
        # Implicit midpoint: x1 = x + dt f((x + x1)/2), solved by fixed-point iteration.
        _rhs(x, tau_mid[k], J, Jb_inv, Is, ks, cs, u, k_nd, M_nd, lag, tq_kind, tq_value, scratch, f)
        for i in range(N_STATE):
            x1[i] = x[i] + dt * f[i]
        for it in range(60):
            for i in range(N_STATE):
                xm[i] = 0.5 * (x[i] + x1[i])
            _rhs(xm, tau_mid[k], J, Jb_inv, Is, ks, cs, u, k_nd, M_nd, lag, tq_kind, tq_value, scratch, f)
            delta = 0.0
            scale = 0.0
            for i in range(N_STATE):
                x_new[i] = x[i] + dt * f[i]
                d = abs(x_new[i] - x1[i])
                if d > delta:
                    delta = d
                a = abs(x_new[i])
                if a > scale:
                    scale = a
                x1[i] = x_new[i]
            if delta <= 1e-16 * (1.0 + scale):
                break
        for i in range(3):
            rate_mid[i] = 0.5 * (x[i] + x1[i])
        propagate(q, rate_mid, dt, q1)
        for i in range(N_STATE):
            x[i] = x1[i]
        for i in range(4):
            q[i] = q1[i]
    return x, q


class Dynamics:
    """The integrator with its parameters and state, stepped span by span."""

    def __init__(self, params: DynamicsParams, dt: float,
                 torque_terms: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """torque_terms: (kinds, values) of torque effects of the rate (effects/compiled.py TORQUE_KINDS)."""
        self.p = params
        self.dt = dt
        self.torque_terms = torque_terms or (np.zeros(0, np.int64), np.zeros(0))
        self.x = np.zeros(N_STATE)
        self.q = np.array([1.0, 0.0, 0.0, 0.0])

    def reset(self, rate_rad_s: np.ndarray, q: np.ndarray | None = None) -> None:
        """Start from a rate with the liquid at rest relative to the tank and settled."""
        self.x = np.zeros(N_STATE)
        self.x[0:3] = rate_rad_s
        self.x[5] = float(np.dot(rate_rad_s, rate_rad_s))
        self.q = np.array([1.0, 0.0, 0.0, 0.0]) if q is None else np.asarray(q, float).copy()

    def run(self, tau_mid: np.ndarray, tau_node: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate len(tau_mid) steps: node states (n, 6), derivatives (n, 6), attitudes (n, 4)."""
        n = len(tau_mid)
        out_x = np.empty((n, N_STATE))
        out_xd = np.empty((n, N_STATE))
        out_q = np.empty((n, 4))
        p = self.p
        self.x, self.q = integrate(self.x, self.q, self.dt, np.ascontiguousarray(tau_mid),
                                   np.ascontiguousarray(tau_node), p.J, p.Jb_inv, p.slosh_inertia,
                                   p.slosh_k, p.slosh_c, p.slosh_axis, p.k_nd, p.M_nd, p.cm_lag_s,
                                   *self.torque_terms, out_x, out_xd, out_q)
        return out_x, out_xd, out_q

    def damping_torque(self, rate_rad_s: np.ndarray) -> np.ndarray:
        """The nutation-damping torque at the given rates (n, 3), N m (nutation_damping)."""
        w = np.ascontiguousarray(rate_rad_s, dtype=float)
        out = np.empty_like(w)
        for n in range(len(w)):
            nutation_damping(self.p.k_nd, self.p.M_nd, w[n], out[n])
        return out
