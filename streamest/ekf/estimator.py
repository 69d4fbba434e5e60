"""The EKF behind the one estimator interface (spec/estimator.py): feed spans, finish, results.

Causal: each span is filtered as it arrives (ekf/step.py), so the same object serves a replay and
the live monitor. With smooth=True the smoother runs at finish() over the filter's recorded
kernel calls. Traces: "ekf" (the filter's output samples) and, smoothed, "smoother".
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..config.body import Body
from ..preprocess.free_flight import recording_window_s
from ..spec.estimator import Results, Trace
from ..spec.model_file import FilterModel, check_fits, load_model
from ..telemetry.frames import Telemetry
from ..telemetry.mcap_io import Recording
from . import smoother
from .noise import measure_noise
from .output import summary
from .state import EkfRun, initial_state, set_afresh
from .step import finish, run_span

PRIOR_RATE_FRAMES = 30  # the prior's rate: the mean of the first second's gyro frames


class Ekf:
    """The streaming EKF over one stream of telemetry."""

    name = "ekf"

    def __init__(self, body: Body, model: FilterModel, *, smooth: bool = False,
                 prior_mean: dict[str, np.ndarray] | None = None, noise_var: tuple | None = None,
                 afresh_at: tuple[float, str] | None = None, window_s: tuple | None = None) -> None:
        """afresh_at = (t_s, block): at t_s the zero-mean block (an error term) starts again from its
        prior, uncorrelated, while the rest of the state carries on (run.before_afresh holds the state
        just before); prior_mean: block -> the prior's mean where initial_state's is not wanted;
        noise_var: the measurement noise of one update measured on the data (noise.measure_noise)."""
        for name in (prior_mean or {}):
            if not model.layout.has(name):
                raise ValueError(f"replay: prior_mean names {name!r}, not a block of the model's state")
        if afresh_at is not None and not model.layout.has(afresh_at[1]):
            raise ValueError(f"replay: afresh_at names {afresh_at[1]!r}, not a block of the model's state")
        self.body, self.model, self.smooth = body, model, smooth
        self.prior_mean, self.noise_var, self.afresh_at, self.window_s = prior_mean or {}, noise_var, afresh_at, window_s
        self.run: EkfRun | None = None

    def feed(self, span: Telemetry, source: str = "") -> None:
        """Filter the next span (the first one with frames sets the prior), within the window if one is set."""
        if self.window_s is not None:
            span = span.between(int(self.window_s[0] * 1e9), int(self.window_s[1] * 1e9))
        if self.run is None:
            if not len(span.frames):
                return
            g = span.frames.gyro_rad_s[:PRIOR_RATE_FRAMES].astype(float).mean(axis=0)
            x0, P0 = initial_state(self.model, self.body, g @ np.linalg.pinv(self.body.gyro.axes).T)
            for name, mean in self.prior_mean.items():
                x0[self.model.layout.slices[name]] = mean
            self.run = EkfRun(self.model, self.body, x0, P0, window_s=self.window_s, noise_var=self.noise_var)
            if self.smooth:
                self.run.calls = smoother.Calls()
        run = self.run
        if self.afresh_at is not None and len(span.frames) and span.frames.t_s[-1] >= self.afresh_at[0]:
            t_ns = int(round(self.afresh_at[0] * 1e9))
            run_span(run, span.between(None, t_ns))
            finish(run)
            run.before_afresh = (run.x.copy(), run.P.copy())
            L = run.model.layout
            name = self.afresh_at[1]
            set_afresh(run, name, 0.0, L.initial_sigma[L.slices[name]], np.zeros(L.n, bool))
            span, self.afresh_at = span.between(t_ns, None), None
        run_span(run, span)

    def finish(self, progress: Callable[[float], None] | None = None) -> None:
        """Filter the held-back tail; with smooth, the smoother's pass (progress: its fraction done)."""
        if self.run is None:
            raise ValueError("no MSS frames to filter")
        finish(self.run)
        if self.smooth:
            run = self.run
            run.smoothed = smoother.smooth(run.calls, run.model.layout, run.x, run.P, progress)
            run.calls = None

    def results(self) -> Results:
        """The summary (ekf/output.summary: no truth, that is for reports), the traces, the run."""
        run = self.run
        return Results(self.name, summary(run), traces(run), state=run)


def for_recording(rec: Recording, model_path: str | Path | None = None, body: Body | None = None, *,
                  smooth: bool = False, window_s: tuple[float, float] | None = None,
                  afresh_at: tuple[float, str] | None = None, prior_mean: dict[str, np.ndarray] | None = None,
                  noise_window_s: tuple[float, float] | None = None) -> Ekf:
    """The EKF to be fed this recording: its body (unless given) and model file (None: the one the body
    names), only its free flight for an imported log (unless window_s), the noise measured on the data
    where the model file says noise = "from_data" (on noise_window_s, else the window)."""
    recorded = rec.body()
    check_fits(recorded, body or recorded, model_path, rec.path)
    body = body or recorded
    model = load_model(body, model_path)
    if window_s is None:
        window_s = recording_window_s(rec)  # an imported log: only its free flight is rigid-body motion
    if smooth and (window_s is not None or afresh_at is not None):
        raise ValueError("replay: smooth cannot be combined with window_s, afresh_at or a free-flight window")
    noise = measure_noise(rec, body, model.average_frames, noise_window_s or window_s) if model.noise_from_data else None
    return Ekf(body, model, smooth=smooth, prior_mean=prior_mean, noise_var=noise, afresh_at=afresh_at,
               window_s=window_s)


def traces(run: EkfRun) -> dict[str, Trace]:
    """The filter's output trace ("ekf") and, after the smoother, the smoothed one ("smoother")."""
    L = run.model.layout
    out = {"ekf": Trace(np.concatenate(run.trace_t) if run.trace_t else np.zeros(0),
                        np.concatenate(run.trace_x) if run.trace_x else np.zeros((0, L.n)),
                        np.concatenate(run.trace_sig) if run.trace_sig else np.zeros((0, L.n)),
                        L.names, L.initial_sigma)}
    sm = run.smoothed
    if sm is not None:
        out["smoother"] = Trace(sm.t, sm.x, sm.sigma, L.names, L.initial_sigma)
    return out
