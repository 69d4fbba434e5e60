"""The analytic constant-torque solution of Euler's equations near uniform spin (Eqs. 5-8).

Principal axes, Omega = [Omega1, Omega2, Omega3]; W0 is the spin about e3 (any sign here: the
paper takes W0 > 0; with E1, E2 built from |W0| and the signed nutation rate n = W0 s the same
formulas hold for either spin direction).

    Omega1(t) = E1 [c11 + c21 u + c31 cos(nu) - c32 sin(nu)]
    Omega2(t) = E2 [c12 + c22 u + c32 cos(nu) + c31 sin(nu)]          (5)
    Omega3(t) = W0 (1 + 2 a t),    u = t + a t^2

with c11 + i c12 = i psi (1 + i a/n)/n, c21 + i c22 = -i a psi/n, c31 + i c32 = m(0) - (c11 + i c12)
(Eq. 6 written in complex form), m = Omega1/E1 + i Omega2/E2 and psi = tau1/(A E1) + i tau2/(B E2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .inertia import nutation_ratio


@dataclass(frozen=True)
class NutationCoefficients:
    """The coefficients of Eq. 5 for one interval, with the scales that go with them."""

    E1: float
    E2: float
    W0: float  # rad/s, signed spin about e3
    n: float  # rad/s, signed nutation rate (W0 s)
    a: float  # 1/s, spin acceleration / (2 W0)
    c11: float
    c12: float
    c21: float
    c22: float
    c31: float
    c32: float


def scales(A: float, B: float, C: float, W0: float) -> tuple[float, float, float]:
    """E1 = [B|W0|/(C-A)]^1/2, E2 = [A|W0|/(C-B)]^1/2 and the signed nutation rate n = W0 s."""
    E1 = np.sqrt(B * abs(W0) / (C - A))
    E2 = np.sqrt(A * abs(W0) / (C - B))
    return float(E1), float(E2), float(W0 * nutation_ratio(A, B, C))


def coefficients(A: float, B: float, C: float, rate0_principal: np.ndarray,
                 torque_principal: np.ndarray) -> NutationCoefficients:
    """Eq. 6: the coefficients of Eq. 5 from the initial principal rate and a constant torque."""
    w0 = np.asarray(rate0_principal, float)
    tau = np.asarray(torque_principal, float)
    W0 = float(w0[2])
    E1, E2, n = scales(A, B, C, W0)
    psi = tau[0] / (A * E1) + 1j * tau[1] / (B * E2)
    m0 = w0[0] / E1 + 1j * w0[1] / E2
    # The spin acceleration includes the gyroscopic mean (A-B)<Omega1 Omega2> = (A-B) E1 E2 c11 c12
    # that the transverse torque sets up (the second term of Eq. 7's tau3); a and c1 depend on
    # each other only at O(a/n), so a few fixed-point passes converge to round-off.
    a = tau[2] / (2.0 * C * W0)
    for _ in range(4):
        c1 = 1j * psi * (1.0 + 1j * a / n) / n
        a = (tau[2] + (A - B) * E1 * E2 * c1.real * c1.imag) / (2.0 * C * W0)
    c1 = 1j * psi * (1.0 + 1j * a / n) / n
    c2 = -1j * a * psi / n
    c3 = m0 - c1
    return NutationCoefficients(E1, E2, W0, n, a, c1.real, c1.imag, c2.real, c2.imag, c3.real, c3.imag)


def rates(t_s: np.ndarray, k: NutationCoefficients) -> np.ndarray:
    """Eq. 5: principal-axis rates (N, 3), rad/s, at times t_s from the interval start."""
    t = np.asarray(t_s, float)
    u = t + k.a * t * t
    cn, sn = np.cos(k.n * u), np.sin(k.n * u)
    out = np.empty((t.size, 3))
    out[:, 0] = k.E1 * (k.c11 + k.c21 * u + k.c31 * cn - k.c32 * sn)
    out[:, 1] = k.E2 * (k.c12 + k.c22 * u + k.c32 * cn + k.c31 * sn)
    out[:, 2] = k.W0 * (1.0 + 2.0 * k.a * t)
    return out


def torque_from_coefficients(A: float, B: float, C: float, k: NutationCoefficients) -> np.ndarray:
    """Eq. 7: principal-axis torque, N m, from the constant coefficients of Eq. 5."""
    n, a = k.n, k.a
    d = n * n + a * a
    tau1 = A * k.E1 * n * n * (-a * k.c11 + n * k.c12) / d
    tau2 = -B * k.E2 * n * n * (n * k.c11 + a * k.c12) / d
    # The paper's (B-A) W0^2 c11 c12 / n, written as E1 E2 = W0^2/n (W0 > 0) so that it keeps the
    # sign of the gyroscopic mean (A-B)<Omega1 Omega2> for either spin direction.
    tau3 = 2.0 * a * C * k.W0 + (B - A) * k.E1 * k.E2 * k.c11 * k.c12
    return np.array([tau1, tau2, tau3])


def mean_rates(k: NutationCoefficients, cycles: int) -> np.ndarray:
    """Eq. 8: principal rates averaged over an integer number N of nutation cycles, rad/s."""
    span = np.pi * cycles / abs(k.n)
    return np.array([k.E1 * (k.c11 + k.c21 * span), k.E2 * (k.c12 + k.c22 * span),
                     k.W0 * (1.0 + 2.0 * k.a * span)])
