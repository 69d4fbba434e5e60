"""The torque about the spin axis per interval, from the fitted rate history alone.

Along the spin axis s the gyroscopic term of Euler's equations vanishes (s . (Omega x J Omega) = 0
for Omega along s), so s^T J Omega'_mean is the external torque about s (Eq. 15's spin
acceleration times the moment about the spin axis), with J the preflight tensor (the paper fixes
C from preflight). Its standard error is the rate fit's on the u coefficient of Eq. 5's form. The
transverse torques need J's products of inertia to parts in 1e5 at 0.6 rad/s and are not used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..preprocess.leak_onset import leak_onset_s
from .database import IntervalData, PassData


@dataclass(frozen=True)
class SpinTorques:
    """Per interval: the torque about the spin axis, N m, its standard error, the axis (tank axes)."""

    torque_N_m: np.ndarray  # (J,)
    sigma_N_m: np.ndarray  # (J,)
    spin_axis: np.ndarray  # (J, 3) unit, tank axes
    t_mid_s: np.ndarray  # (J,)
    rate_rad_s: np.ndarray | None = None  # (J, 3) mean rates, tank axes (torque effects of the rate)


def spin_torques(db: list[IntervalData], J_kg_m2: np.ndarray, sample_rate_hz: float) -> SpinTorques:
    """s^T J Omega'_mean of each interval, with the rate fit's standard error (see the module)."""
    tau, sig, axes, tm, rates = [], [], [], [], []
    for iv in db:
        f = iv.fit
        w = f.mean_rate()
        s = w / np.linalg.norm(w)
        wd = f.mean_rate_dot()
        # The fit's samples: iv.t_s holds every 10th frame, so X^T X over all of them is 10 times its sum.
        X = f.basis(iv.t_s)
        cov = np.linalg.pinv(X.T @ X) * (len(iv.t_s) / max((iv.t1_s - iv.t0_s) * sample_rate_hz, 1.0))
        # Omega'_mean = c_u (1 + a d) (d/dt of u = t + a t^2, averaged); per tank axis var(c_u) = rms^2 cov_uu.
        g = (J_kg_m2 @ s) * (1.0 + f.a_per_s * f.duration_s)
        var = float(np.sum(g ** 2 * f.residual_rms_rad_s ** 2) * cov[1, 1])
        tau.append(float(s @ J_kg_m2 @ wd))
        sig.append(np.sqrt(var))
        axes.append(s)
        tm.append(0.5 * (iv.t0_s + iv.t1_s))
        rates.append(w)
    return SpinTorques(np.array(tau), np.array(sig), np.array(axes), np.array(tm), np.array(rates).reshape(-1, 3))


@dataclass(frozen=True)
class TorqueLaw:
    """A weighted least-squares fit of the spin-axis torques to named regressors (columns)."""

    names: tuple[str, ...]
    coefficients: np.ndarray  # (K,) in N m per unit of each regressor
    stderr: np.ndarray  # (K,) scaled by the fit's own residual variance (chi2 / dof)
    rss: float  # weighted residual sum of squares
    dof: int
    residual_N_m: np.ndarray  # (J,)

    @property
    def residual_rms_N_m(self) -> float:
        """The rms of the residual torques, N m."""
        return float(np.sqrt(np.mean(self.residual_N_m ** 2)))


def base_columns(db: list[IntervalData]) -> dict[str, np.ndarray]:
    """The torque law every model has: a constant and, where HPT varies, the leak's torque per bar
    (the paper's leak: force and torque proportional to HPT)."""
    hpt = np.array([iv.hpt_bar for iv in db], float)
    cols = {"constant": np.ones(len(db))}
    if np.ptp(hpt) > 1.0:
        cols["hpt"] = hpt
    return cols


def fit_law(st: SpinTorques, columns: dict[str, np.ndarray], rows: np.ndarray | None = None) -> TorqueLaw:
    """Fit tau_j = sum_k c_k x_jk by weighted least squares (weights 1/sigma_j^2) over `rows` (all: None)."""
    rows = np.arange(len(st.torque_N_m)) if rows is None else np.asarray(rows)
    X = np.column_stack([np.asarray(v, float)[rows] for v in columns.values()])
    w = 1.0 / st.sigma_N_m[rows]
    coef, *_ = np.linalg.lstsq(X * w[:, None], st.torque_N_m[rows] * w, rcond=None)
    r = st.torque_N_m[rows] - X @ coef
    dof = len(rows) - np.linalg.matrix_rank(X * w[:, None])
    rss = float(np.sum((r * w) ** 2))
    cov = np.linalg.pinv((X * w[:, None]).T @ (X * w[:, None])) * (rss / max(dof, 1))
    return TorqueLaw(tuple(columns), coef, np.sqrt(np.diag(cov)), rss, int(dof), r)


def leak_onset(passes: list[PassData], db: list[IntervalData]) -> float:
    """The leak's onset over all passes, s (preprocess/leak_onset.py)."""
    events = [e for p in passes for e in p.events]
    return leak_onset_s(events, db[0].hpt_bar, min(p.start_s for p in passes))


def law_summary(law: TorqueLaw) -> dict:
    """A torque law as JSON: residual rms, chi2 per dof, coefficients with standard errors."""
    return {"torque_residual_rms_N_m": law.residual_rms_N_m, "chi2_per_dof": law.rss / max(law.dof, 1),
            "coefficients": {n: {"value": float(v), "sigma": float(s)}
                             for n, v, s in zip(law.names, law.coefficients, law.stderr)}}
