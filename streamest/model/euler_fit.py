"""Per interval: the nutation frequency, then a least-squares fit of each rate component to
[1, u, cos(nu), sin(nu)], u = t + a t^2 (the functional form of Eq. 5), and the means of Eq. 8.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

COLUMNS = ("const", "u", "cos", "sin")


@dataclass
class RateFit:
    """The fit of one interval's rate history (tank axes)."""

    t0_s: float
    duration_s: float
    nutation_rate_rad_s: float  # signed like the spin (n = W0 s)
    a_per_s: float  # spin acceleration / (2 W0)
    coefficients: np.ndarray  # (3, 4) rows: tank axes X, Y, Z; columns COLUMNS
    residual_rms_rad_s: np.ndarray  # (3,)
    normal_inverse: np.ndarray | None = None  # (4, 4) (X^T X)^-1 of the fit's regressors

    def coefficient_covariance(self) -> np.ndarray | None:
        """(3, 4, 4) per tank axis: the coefficients' covariance from the white-noise residual, rad^2/s^2."""
        if self.normal_inverse is None:
            return None
        return self.residual_rms_rad_s[:, None, None] ** 2 * self.normal_inverse[None, :, :]

    def basis(self, t_s: np.ndarray) -> np.ndarray:
        """The regressors (N, 4) at absolute times t_s."""
        return _basis(np.asarray(t_s, float) - self.t0_s, self.nutation_rate_rad_s, self.a_per_s)

    def rates(self, t_s: np.ndarray) -> np.ndarray:
        """Fitted rate (N, 3), rad/s, tank axes."""
        return self.basis(t_s) @ self.coefficients.T

    def rate_dots(self, t_s: np.ndarray) -> np.ndarray:
        """Time derivative of the fitted rate (N, 3), rad/s^2."""
        t = np.asarray(t_s, float) - self.t0_s
        n, a = self.nutation_rate_rad_s, self.a_per_s
        du = 1.0 + 2.0 * a * t
        u = t + a * t * t
        d = np.column_stack([np.zeros_like(t), du, -n * du * np.sin(n * u), n * du * np.cos(n * u)])
        return d @ self.coefficients.T

    def mean_rate(self) -> np.ndarray:
        """Eq. 8: the rate averaged over the interval (an integer number of cycles), rad/s."""
        t = self.t0_s + np.linspace(0.0, self.duration_s, 2001)
        return np.trapezoid(self.rates(t), t, axis=0) / self.duration_s

    def mean_rate_dot(self) -> np.ndarray:
        """Mean angular acceleration over the interval, rad/s^2."""
        return (self.rates(np.array([self.t0_s + self.duration_s]))[0]
                - self.rates(np.array([self.t0_s]))[0]) / self.duration_s


def _basis(t: np.ndarray, n: float, a: float) -> np.ndarray:
    u = t + a * t * t
    return np.column_stack([np.ones_like(t), u, np.cos(n * u), np.sin(n * u)])


def _lsq(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coef, y - X @ coef


def nutation_rate_estimate(t_s: np.ndarray, transverse: np.ndarray, guess: float, a_per_s: float = 0.0) -> float:
    """|n| from the periodogram of the transverse rates (principal e1 + i e2), refined by least squares.

    The phase runs as n u with u = t + a t^2 (Eq. 5), so the search is in u.
    """
    t = t_s - t_s[0]
    t = t + a_per_s * t * t
    z = transverse[:, 0] + 1j * transverse[:, 1]
    z = z - np.polyval(np.polyfit(t, z.real, 1), t) - 1j * np.polyval(np.polyfit(t, z.imag, 1), t)
    span = t[-1] - t[0]
    lo, hi = 0.3 * abs(guess), 3.0 * abs(guess)
    freqs = np.linspace(lo, hi, 600)
    dt = float(np.median(np.diff(t)))
    step = max(1, int(round(0.5 / dt)))  # the periodogram needs no more than 2 Hz of the 30 Hz data
    tt, zz = t[::step], z[::step]
    # Either sense of rotation (the sign of n follows the spin), and an elliptic cone has both.
    power = np.array([np.abs(np.sum(zz * np.exp(-1j * w * tt))) ** 2 + np.abs(np.sum(zz * np.exp(1j * w * tt))) ** 2
                      for w in freqs])
    w0 = freqs[int(np.argmax(power))]

    def cost(w: float) -> float:
        X = np.column_stack([np.ones_like(t), t, np.cos(w * t), np.sin(w * t)])
        return float(sum(np.sum(_lsq(X, transverse[:, k])[1] ** 2) for k in range(2)))

    half = 2 * np.pi / span * 0.5 + (freqs[1] - freqs[0])
    res = minimize_scalar(cost, bounds=(max(w0 - half, 1e-6), w0 + half), method="bounded",
                          options={"xatol": 1e-9})
    return float(res.x)


def fit_interval(t_s: np.ndarray, rate_tank: np.ndarray, principal_axes: np.ndarray,
                 nutation_guess_rad_s: float) -> RateFit:
    """Fit Eq. 5's functional form to the rates (tank axes) of one interval.

    `principal_axes` (columns e1, e2, e3 in tank axes) need only be approximately right: they
    separate the spin from the transverse rates for the frequency estimate.
    """
    t0 = float(t_s[0])
    t = t_s - t0
    wp = rate_tank @ principal_axes
    spin_coef = np.polyfit(t, wp[:, 2], 1)
    W0 = spin_coef[1]
    a = spin_coef[0] / (2.0 * W0) if abs(W0) > 1e-9 else 0.0
    n_abs = nutation_rate_estimate(t_s, wp[:, :2], nutation_guess_rad_s, a)
    n = float(np.sign(W0) * n_abs) if W0 != 0 else n_abs
    X = _basis(t, n, a)
    coef, resid = _lsq(X, rate_tank)
    return RateFit(t0, float(t[-1] - t[0]) + float(np.median(np.diff(t))), n, float(a), coef.T,
                   np.sqrt(np.mean(resid ** 2, axis=0)), np.linalg.inv(X.T @ X))
