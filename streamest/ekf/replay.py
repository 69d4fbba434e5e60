"""Replay a recording through the EKF, span by span, causally (no look-ahead): the driver.

It reads the recording chunk by chunk (truth topics never) and hands each span to ekf/step.py,
which does the rest through the preprocessing below the estimators (preprocess/: the pieces, the
blocks, the telemetry context, the model's inputs); the live monitor hands its spans to the same
step, so that its estimates equal replay's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..config.body import Body
from ..preprocess.free_flight import recording_window_s
from ..spec.model_file import load_model
from ..telemetry.mcap_io import Recording
from . import smoother
from .noise import measure_noise
from .state import EkfRun, initial_state, set_afresh
from .step import finish, run_span

__all__ = ["replay", "EkfRun"]


def replay(path: str | Path, model_path: str | Path | None = None, body: Body | None = None,
           progress: Callable[[float], None] | None = None, smooth: bool = False,
           window_s: tuple[float, float] | None = None, afresh_at: tuple[float, str] | None = None,
           prior_mean: dict[str, np.ndarray] | None = None,
           noise_window_s: tuple[float, float] | None = None) -> EkfRun:
    """Run the EKF over a recording (truth topics are never read); smooth=True adds the RTS pass (run.smoothed).

    prior_mean: block name -> the prior's mean for that block instead of initial_state's (an
    iterated filter re-centring a block the body does not describe, e.g. a rotor's k).

    window_s = (start, end), s of recording time: filter only the telemetry in [start, end).
    noise_window_s: where a model file's noise = "from_data" is measured, if not on the window
    filtered (a part of a throw filtered with the whole throw's noise, so that the two filters
    weigh the data alike).
    afresh_at = (t_s, block): at t_s the zero-mean block (an error term) starts again from its
    prior, uncorrelated, while the rest of the state carries on; run.before_afresh = (x, P) just
    before. The block's final estimate then rests on the data after t_s alone (the diagnosis'
    replication on the second half, without a cold start).
    """
    rec = Recording(path)
    body = body or rec.body()
    model = load_model(body, model_path)
    if window_s is None:
        window_s = recording_window_s(rec)  # an imported log: only its free flight is rigid-body motion
    run = None
    end_ns = max((c.end_ns for c in rec.chunks), default=1)
    start_ns = min((c.start_ns for c in rec.chunks), default=0)
    share = 0.5 if smooth else 1.0  # the smoother's backward pass costs about as much as the forward one
    if smooth and (window_s is not None or afresh_at is not None):
        raise ValueError("replay: smooth cannot be combined with window_s, afresh_at or a free-flight window")
    if afresh_at is not None and not model.layout.has(afresh_at[1]):
        raise ValueError(f"replay: afresh_at names {afresh_at[1]!r}, not a block of the model's state")
    for _i, span in rec.chunk_spans():
        if window_s is not None:
            span = span.between(int(window_s[0] * 1e9), int(window_s[1] * 1e9))
        if not len(span.frames) and run is None:
            continue
        if progress:
            progress(share * min(1.0, (int(span.frames.t_ns[-1]) - start_ns) / max(end_ns - start_ns, 1)))
        if run is None:
            x0, P0 = initial_state(model, body, span.frames.gyro_rad_s[:30].astype(float).mean(axis=0) @ np.linalg.pinv(body.gyro.axes).T)
            for name, mean in (prior_mean or {}).items():
                if not model.layout.has(name):
                    raise ValueError(f"replay: prior_mean names {name!r}, not a block of the model's state")
                x0[model.layout.slices[name]] = mean
            run = EkfRun(model, body, x0, P0, window_s=window_s)
            if model.noise_from_data:
                run.noise_var = measure_noise(rec, body, model.average_frames, noise_window_s or window_s)
        if smooth and run.calls is None:
            run.calls = smoother.Calls()
        if afresh_at is not None and len(span.frames) and span.frames.t_s[-1] >= afresh_at[0]:
            t_ns = int(round(afresh_at[0] * 1e9))
            run_span(run, span.between(None, t_ns))
            finish(run)
            run.before_afresh = (run.x.copy(), run.P.copy())
            name = afresh_at[1]
            sl = run.model.layout.slices[name]
            set_afresh(run, name, 0.0, run.model.layout.initial_sigma[sl], np.zeros(run.model.layout.n, bool))
            span, afresh_at = span.between(t_ns, None), None
        run_span(run, span)
    if run is not None:
        finish(run)
    if run is None:
        raise ValueError(f"{path}: no MSS frames to filter" + (f" in {window_s} s" if window_s else ""))
    if smooth:
        run.smoothed = smoother.smooth(run.calls, run.model.layout, run.x, run.P,
                                       (lambda u: progress(0.5 + 0.5 * u)) if progress else None)
        run.calls = None
    return run
