"""The nutation estimator: A/C and B/C from the gyros alone, window by window, as the pass streams in.

The paper's inertia identification (Eqs. 5-15) without the accelerometers and without the batch
path's interval selection: the gyro rates (tank axes) are gathered into windows of quiet data (no
firing, nor its slosh's settling, within; no gap), each closed once it holds WINDOW_CYCLES nutation
periods at the current spin (and at least MIN_S); Eq. 5's form is fitted to it (model/euler_fit)
and Eqs. 9-15 give the principal moments with their formal sigma from the fit's noise
(model/identification.identify_with_noise), so A/C and B/C with C fixed at the preflight value, as
the EKF's state has them. Causal: each window's estimate stands once the window closes, so the
live monitor could run it beside the EKF.

What it is for: an independent cross-check of the EKF's inertia ratios on the same telemetry,
estimated from the nutation alone (compare --estimator nutation sets it against the batch too).
It knows no gyro bias (the batch and the EKF estimate it): a bias of b shifts the ratios by about
b / spin of their distance from 1, below their sigma for the gyros' specified bias.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config.body import Body
from ..interval_method.intervals import MIN_S, SETTLE_S
from ..model import euler_fit, identification
from ..model.inertia import nutation_ratio, principal_axes
from ..spec.estimator import EstimatorSpec, Results, Trace
from ..telemetry.frames import Telemetry

WINDOW_CYCLES = 3  # nutation periods per window (the batch's intervals hold as many)
GAP_S = 2.0  # frames further apart start a new window
NAMES = ("inertia_ratios.A_over_C", "inertia_ratios.B_over_C")


class Nutation:
    """A/C, B/C per window of quiet gyro data (module docstring)."""

    name = "nutation"

    def __init__(self, body: Body, window_cycles: float = WINDOW_CYCLES, min_s: float = MIN_S,
                 settle_s: float = SETTLE_S) -> None:
        self.body, self.window_cycles, self.min_s, self.settle_s = body, window_cycles, min_s, settle_s
        p = principal_axes(body.preflight_inertia_kg_m2)
        self.Q0, self.C = p.axes, body.preflight_major_moment_kg_m2
        self.s0 = nutation_ratio(*p.moments_kg_m2)  # nutation rate over spin rate, for the window's length
        self.G_inv = np.linalg.pinv(body.gyro.axes)
        self.t: list[np.ndarray] = []
        self.w: list[np.ndarray] = []
        self.excluded: list[tuple[float, float]] = []  # (from, to) s: a firing and its settling
        self.windows: list[dict] = []

    def feed(self, span: Telemetry, source: str = "") -> None:
        """Add the span's quiet gyro frames to the window; close and identify it when it holds enough nutation periods."""
        self.excluded += [(e.t_s - 1.0, e.t_s + e.duration_s + self.settle_s) for e in span.events if e.kind == "thruster"]
        f = span.frames
        if not len(f):
            return
        t = f.t_s
        self.excluded = [(a, b) for a, b in self.excluded if b > t[0]]
        w = f.gyro_rad_s.astype(float) @ self.G_inv.T
        keep = np.all(np.isfinite(w), axis=1)
        for a, b in self.excluded:
            keep &= ~((t >= a) & (t < b))
        for a, b in _runs(np.flatnonzero(keep)):
            self._add(t[a:b], w[a:b])

    def _add(self, t: np.ndarray, w: np.ndarray) -> None:
        """Consecutive quiet frames into the window, closing it at the frame where it is long enough
        (so that the windows do not depend on how the telemetry was cut into spans)."""
        while len(t):
            if self.t and t[0] - self.t[-1][-1] > GAP_S:
                self.t, self.w = [], []  # a gap: the window starts again
            t_start = self.t[0][0] if self.t else t[0]
            spin = float(np.linalg.norm(self.w[0][0] if self.w else w[0]))
            needed = max(self.min_s, self.window_cycles * 2 * np.pi / (self.s0 * spin)) if spin > 0 else np.inf
            k = int(np.searchsorted(t, t_start + needed))  # the first frame at which it is long enough
            if k >= len(t):
                self.t.append(t)
                self.w.append(w)
                return
            self.t.append(t[:k + 1])
            self.w.append(w[:k + 1])
            self._close()
            t, w = t[k + 1:], w[k + 1:]

    def _close(self) -> None:
        t, w = np.concatenate(self.t), np.concatenate(self.w)
        self.t, self.w = [], []
        spin = float(np.linalg.norm(w.mean(axis=0)))
        out = {"start_s": float(t[0]), "end_s": float(t[-1]), "spin_rad_s": spin}
        try:
            fit = euler_fit.fit_interval(t, w, self.Q0, self.s0 * spin)
        except (ValueError, np.linalg.LinAlgError) as exc:
            self.windows.append({**out, "note": f"rate fit failed: {exc}"})
            return
        est = identification.identify_with_noise(fit.coefficients, fit.coefficient_covariance(),
                                                 fit.nutation_rate_rad_s, self.Q0, self.C)
        if not est.converged or est.formal_moments_sigma_kg_m2 is None:
            self.windows.append({**out, "note": est.reason or "no formal sigma"})
            return
        out.update({"inertia_ratios": (est.moments_kg_m2[:2] / self.C).tolist(),
                    "inertia_ratios_sigma": (est.formal_moments_sigma_kg_m2[:2] / self.C).tolist(),
                    "nutation_rate_rad_s": fit.nutation_rate_rad_s})
        self.windows.append(out)

    def finish(self) -> None:
        """The end of the telemetry: an unfinished window is not identified."""
        self.t, self.w = [], []

    def results(self) -> Results:
        """The windows (summary) and their A/C, B/C as the trace "nutation" at the windows' middles."""
        done = [x for x in self.windows if "inertia_ratios" in x]
        t = np.array([0.5 * (x["start_s"] + x["end_s"]) for x in done])
        v = np.array([x["inertia_ratios"] for x in done]).reshape(-1, 2)
        s = np.array([x["inertia_ratios_sigma"] for x in done]).reshape(-1, 2)
        summary = {"windows": self.windows, "identified": len(done),
                   "final": {n: {"value": float(np.average(v[:, j], weights=s[:, j] ** -2)),
                                 "sigma": float(np.sum(s[:, j] ** -2) ** -0.5)} for j, n in enumerate(NAMES)}
                   if done else {}}
        return Results(self.name, summary, {"nutation": Trace(t, v, s, NAMES)})


def _runs(idx: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges of consecutive kept frames."""
    if not len(idx):
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    starts = np.r_[idx[0], idx[breaks]]
    ends = np.r_[idx[breaks - 1] + 1, idx[-1] + 1] if len(breaks) else np.array([idx[-1] + 1])
    return list(zip(starts.tolist(), ends.tolist()))


def _open(body: Body, model: str | Path | None = None, *, source=None, **options) -> Nutation:
    """The nutation estimator (no model file: it estimates the inertia ratios alone)."""
    return Nutation(body, **options)


ESTIMATOR = EstimatorSpec("nutation", "A/C and B/C from the gyros alone, per window of quiet data (Eqs. 5-15, "
                          "no accelerometers): an independent cross-check of the EKF's inertia ratios",
                          _open, causal=True, traces=("nutation",), options=("window_cycles", "min_s", "settle_s"))
