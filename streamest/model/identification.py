"""Inertia tensor and torque from one interval's rate fit: the iterative solution of Eqs. 9-15.

The fitted coefficients of the tank-axis rates, a (3 x 4: const, u, cos, sin), seen in the
current principal axes Q, alpha = Q^T a, equal U [principal coefficients of Eq. 5] with
U = Q^T Q_true close to the identity. Eq. 13 is a 2x2 rotation-diagonal-rotation factorisation:
alpha_2x2 = R(eps3) diag(E1, E2) |c3| R(phi), solved here in closed form (the 2x2 SVD), which
gives eps3 and r = E1/E2; Eq. 11 gives eps1, eps2 from the third row; Q <- Q U, until r changes
by less than 1e-6. Then W0 (Eq. 14), s = n/W0, A/C and B/C from r and s with C fixed from the
preflight value, c11 and c12 (Eq. 12), the spin acceleration (Eq. 15) and the torque (Eq. 7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import analytic
from .dynamics import Dynamics, DynamicsParams
from .inertia import ratios_from_r_s, tensor

R_TOLERANCE = 1e-6  # the paper's iteration criterion on r
MAX_ITERATIONS = 50


@dataclass
class InertiaEstimate:
    """One interval's identified inertia and torque."""

    converged: bool
    iterations: int
    r: float
    s: float
    moments_kg_m2: np.ndarray  # A, B, C
    axes: np.ndarray  # principal axes e1, e2, e3 as columns, tank axes
    torque_principal_N_m: np.ndarray
    coefficients: analytic.NutationCoefficients | None
    reason: str = ""
    formal_moments_sigma_kg_m2: np.ndarray | None = None  # from the rate fit's noise (formal_sigma)
    formal_J_sigma_kg_m2: np.ndarray | None = None
    bias_corrected_kg_m2: np.ndarray | None = None  # the noise's bias, already taken off the moments

    @property
    def J_kg_m2(self) -> np.ndarray:
        """The tensor in tank axes, J = Q diag(A, B, C) Q^T."""
        return tensor(self.axes, self.moments_kg_m2)

    @property
    def torque_tank_N_m(self) -> np.ndarray:
        """The torque in tank axes."""
        return self.axes @ self.torque_principal_N_m


def _rot(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def factor_2x2(M: np.ndarray) -> tuple[float, float, float, float]:
    """M = R(theta) diag(d1, d2) R(phi) with |theta| <= pi/4 (Eq. 13's factorisation)."""
    E, F = (M[0, 0] + M[1, 1]) / 2, (M[0, 0] - M[1, 1]) / 2
    G, H = (M[1, 0] + M[0, 1]) / 2, (M[1, 0] - M[0, 1]) / 2
    q, r = np.hypot(E, H), np.hypot(F, G)
    a1, a2 = np.arctan2(G, F), np.arctan2(H, E)
    theta, phi, d1, d2 = (a2 + a1) / 2, (a2 - a1) / 2, q + r, q - r
    # Equivalent factorisations: theta - pi/2 with the diagonal swapped; theta + pi with phi + pi.
    while theta > np.pi / 4:
        theta, phi, d1, d2 = theta - np.pi / 2, phi + np.pi / 2, d2, d1
    while theta < -np.pi / 4:
        theta, phi, d1, d2 = theta + np.pi / 2, phi - np.pi / 2, d2, d1
    return float(theta), float(d1), float(d2), float(phi)


def _small_rotation(eps: np.ndarray) -> np.ndarray:
    """The rotation exp({eps}), orthogonal to round-off (U ~ 1 + {eps})."""
    angle = float(np.linalg.norm(eps))
    if angle < 1e-15:
        return np.eye(3)
    k = eps / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def identify(coefficients_tank: np.ndarray, nutation_rate_rad_s: float, Q0: np.ndarray, C_kg_m2: float
             ) -> InertiaEstimate:
    """Eqs. 9-15 for one interval: coefficients (3, 4) of [1, u, cos(nu), sin(nu)] for the tank-axis rates."""
    a = np.asarray(coefficients_tank, float)
    Q = np.array(Q0, float)
    r_prev = np.inf
    n = float(nutation_rate_rad_s)
    fail = InertiaEstimate(False, 0, np.nan, np.nan, np.full(3, np.nan), Q, np.full(3, np.nan), None)
    for it in range(1, MAX_ITERATIONS + 1):
        alpha = Q.T @ a
        M = alpha[:2, 2:4]
        theta, d1, d2, phi = factor_2x2(M)
        if d1 <= 0 or d2 <= 0:
            fail.reason = "the nutation is too small to factor Eq. 13"
            fail.iterations = it
            return fail
        r = d1 / d2
        P = _rot(theta).T @ M  # = diag(E1, E2) A2(c31, -c32) |c3|-scaled
        # Eq. 11: the third row of U times the first two principal rows.
        rhs = alpha[2, 2:4]
        sys = np.array([[P[1, 0], -P[0, 0]], [P[1, 1], -P[0, 1]]])  # unknowns (eps1, eps2)
        try:
            e1, e2 = np.linalg.solve(sys, rhs)
        except np.linalg.LinAlgError:
            fail.reason = "Eq. 11 is singular"
            fail.iterations = it
            return fail
        eps = np.array([e1, e2, np.tan(theta)])
        Q = Q @ _small_rotation(eps)
        if abs(r - r_prev) < R_TOLERANCE and np.abs(eps).max() < 1e-9:
            break
        r_prev = r
    else:
        fail.reason = f"r did not converge to {R_TOLERANCE} in {MAX_ITERATIONS} iterations"
        fail.iterations = MAX_ITERATIONS
        return fail
    alpha = Q.T @ a
    W0 = float(alpha[2, 0])  # Eq. 14 at eps = 0
    s = abs(n) / abs(W0)
    A_C, B_C = ratios_from_r_s(r, s)
    if not (0 < A_C < B_C < 1):
        fail.reason = f"r = {r:.5f}, s = {s:.5f} give no A < B < C"
        fail.iterations = it
        return fail
    A, B, C = A_C * C_kg_m2, B_C * C_kg_m2, C_kg_m2
    E1, E2, n_model = analytic.scales(A, B, C, W0)
    a_spin = float(alpha[2, 1] / (2 * W0))  # Eq. 15: alpha_23 = 2 a W0 (t/u = 1)
    c11, c12 = alpha[0, 0] / E1, alpha[1, 0] / E2  # Eq. 12 at eps = 0
    c21, c22 = alpha[0, 1] / E1, alpha[1, 1] / E2
    c31, c32 = alpha[0, 2] / E1, -alpha[0, 3] / E1
    k = analytic.NutationCoefficients(E1, E2, W0, float(np.sign(W0) * abs(n)), a_spin, float(c11), float(c12),
                                      float(c21), float(c22), float(c31), float(c32))
    tau = analytic.torque_from_coefficients(A, B, C, k)
    return InertiaEstimate(True, it, float(r), float(s), np.array([A, B, C]), Q, tau, k)


def formal_sigma(coefficients_tank: np.ndarray, covariance: np.ndarray, nutation_rate_rad_s: float,
                 Q0: np.ndarray, C_kg_m2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None] | None:
    """From an interval's rate-fit noise (the coefficients' covariance, (3, 4, 4) per tank axis;
    euler_fit.RateFit) through Eqs. 9-15: 1-sigma of the moments (3,) and of J (3, 3), kg m^2, and
    the moments' bias (3,) that the noise gives them, or None where it cannot be evaluated.

    Along each principal direction of the covariance: the slope by central differences of a
    hundredth of a sigma; the bias from the curvature at one sigma, the second-order (unscented)
    estimate 1/2 sum_k [f(a + s_k) + f(a - s_k) - 2 f(a)]. The bias matters: near A ~ B the noise
    pushes the two apart (r = E1/E2 from a 2x2 SVD), by 0.3 of an interval's sigma at 4e-4 rad/s
    of nutation, a whole group sigma over a group of ten; the correction leaves a third of it.
    None where a slope's fit does not identify (the nutation is too small for its noise)."""
    a = np.asarray(coefficients_tank, float)
    cov = np.asarray(covariance, float)
    f0 = identify(a, nutation_rate_rad_s, Q0, C_kg_m2)
    if not f0.converged:
        return None
    slopes, bias = [], np.zeros(3)
    for k in range(3):
        w, V = np.linalg.eigh(cov[k])
        for j in range(4):
            if w[j] <= 0:
                continue
            step = np.zeros_like(a)
            step[k] = V[:, j] * np.sqrt(w[j])
            up, dn = (identify(a + h * step, nutation_rate_rad_s, Q0, C_kg_m2) for h in (1e-2, -1e-2))
            if not (up.converged and dn.converged):
                return None
            slopes.append(np.concatenate([up.moments_kg_m2 - dn.moments_kg_m2, (up.J_kg_m2 - dn.J_kg_m2).ravel()]) / 2e-2)
            if bias is not None:
                up, dn = identify(a + step, nutation_rate_rad_s, Q0, C_kg_m2), identify(a - step, nutation_rate_rad_s, Q0, C_kg_m2)
                if up.converged and dn.converged:
                    bias = bias + 0.5 * (up.moments_kg_m2 + dn.moments_kg_m2 - 2.0 * f0.moments_kg_m2)
                else:
                    bias = None  # a sigma point beyond A < B: no second-order estimate there
    sig = np.sqrt(np.sum(np.array(slopes) ** 2, axis=0))  # independent unit-sigma directions
    return sig[:3], sig[3:].reshape(3, 3), bias


def identify_with_noise(coefficients_tank: np.ndarray, covariance: np.ndarray | None, nutation_rate_rad_s: float,
                        Q0: np.ndarray, C_kg_m2: float) -> InertiaEstimate:
    """identify, with the formal sigmas of formal_sigma and its noise bias taken off the moments
    (where that keeps A < B); without a covariance, identify alone."""
    est = identify(coefficients_tank, nutation_rate_rad_s, Q0, C_kg_m2)
    if not est.converged or covariance is None:
        return est
    formal = formal_sigma(coefficients_tank, covariance, nutation_rate_rad_s, Q0, C_kg_m2)
    if formal is None:
        return est
    est.formal_moments_sigma_kg_m2, est.formal_J_sigma_kg_m2, bias = formal
    if bias is not None and bias[1] - bias[0] < est.moments_kg_m2[1] - est.moments_kg_m2[0]:
        est.moments_kg_m2 = est.moments_kg_m2 - bias  # C is fixed: its bias is 0
        est.bias_corrected_kg_m2 = bias
    return est


def integrate(J_kg_m2: np.ndarray, torque_tank_N_m: np.ndarray, rate0_rad_s: np.ndarray, n_steps: int,
              dt_s: float) -> np.ndarray:
    """Rates (n_steps, 3), tank axes, of the rigid body J under a constant torque from rate0 (Euler's equations)."""
    dyn = Dynamics(DynamicsParams.rigid_body(J_kg_m2), dt_s)
    dyn.reset(np.asarray(rate0_rad_s, float))
    tau = np.broadcast_to(np.asarray(torque_tank_N_m, float), (n_steps, 3))
    x, _, _ = dyn.run(tau, tau)
    return x[:, 0:3]


def check_by_integration(est: InertiaEstimate, fit_rates, t_s: np.ndarray) -> float:
    """Integrate Euler's equations from the identified J, torque and initial rate; rms difference
    from the fitted rates over the interval, rad/s (the paper's Figs. 9-10)."""
    w_fit = fit_rates(t_s)
    x = integrate(est.J_kg_m2, est.torque_tank_N_m, w_fit[0], len(t_s) - 1, float(np.median(np.diff(t_s))))
    return float(np.sqrt(np.mean((x - w_fit[1:]) ** 2)))


def aggregate(estimates: list[InertiaEstimate], nutation_magnitudes_rad_s: list[float] | None = None) -> dict:
    """The group's values over its converged intervals (the paper's case tables).

    `J_kg_m2`, `principal_moments_kg_m2` and `torque_N_m` are means weighted by the squared
    nutation magnitude: the rate noise is the same in every interval and the nutation carries the
    information, so an interval's variance goes as 1/amplitude^2 (a late interval of case 2, at
    4.5e-4 rad/s, is six times noisier than the first at 2.6e-3). The `*_std_*` values are the
    plain scatter between intervals (what the paper reports), `*_unweighted` the paper's plain means.
    """
    idx = [i for i, e in enumerate(estimates) if e.converged]
    if not idx:
        return {"intervals": 0}
    ok = [estimates[i] for i in idx]
    amp = np.ones(len(ok)) if nutation_magnitudes_rad_s is None else np.array([nutation_magnitudes_rad_s[i] for i in idx])
    w = amp ** 2 / np.sum(amp ** 2)
    J = np.array([e.J_kg_m2 for e in ok])
    mom = np.array([e.moments_kg_m2 for e in ok])
    tau = np.array([e.torque_principal_N_m for e in ok])
    ddof = 1 if len(ok) > 1 else 0
    n_eff = 1.0 / np.sum(w ** 2)

    def wmean(x):
        return np.tensordot(w, x, axes=1)

    def wstderr(x):
        return np.sqrt(np.tensordot(w, (x - wmean(x)) ** 2, axes=1) / max(n_eff - 1, 1.0))

    # The scatter of two to five intervals says little about the error (it came out 10x too small
    # at 0.46 rad/s on a 6 h pass, z 19): the group's sigma is never below what the intervals' own
    # noise gives (formal_sigma, the weighted mean's); a single interval without it has no sigma.
    formal_m = [e.formal_moments_sigma_kg_m2 for e in ok]
    formal_J = [e.formal_J_sigma_kg_m2 for e in ok]
    if all(f is not None for f in formal_m):
        fm = np.sqrt(np.tensordot(w ** 2, np.array(formal_m) ** 2, axes=1))
        fJ = np.sqrt(np.tensordot(w ** 2, np.array(formal_J) ** 2, axes=1))
    else:
        fm, fJ = np.full(3, np.nan), np.full((3, 3), np.nan)
    se_m = np.fmax(wstderr(mom), fm) if len(ok) > 1 else fm
    se_J = np.fmax(wstderr(J), fJ) if len(ok) > 1 else fJ
    return {"intervals": len(ok), "effective_intervals": float(n_eff),
            "J_kg_m2": wmean(J).tolist(), "J_std_kg_m2": J.std(0, ddof=ddof).tolist(),
            "J_stderr_kg_m2": se_J.tolist(), "J_formal_kg_m2": fJ.tolist(),
            "J_unweighted_kg_m2": J.mean(0).tolist(),
            "principal_moments_kg_m2": wmean(mom).tolist(),
            "principal_moments_std_kg_m2": mom.std(0, ddof=ddof).tolist(),
            "principal_moments_stderr_kg_m2": se_m.tolist(), "principal_moments_formal_kg_m2": fm.tolist(),
            "principal_moments_unweighted_kg_m2": mom.mean(0).tolist(),
            "torque_N_m": wmean(tau).tolist(), "torque_std_N_m": tau.std(0, ddof=ddof).tolist(),
            "torque_unweighted_N_m": tau.mean(0).tolist(), "torque_frame": "principal axes"}
