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
from ..spec.estimator import feed_recording
from ..telemetry.mcap_io import Recording
from .estimator import for_recording
from .state import EkfRun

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
    est = for_recording(rec, model_path, body, smooth=smooth, window_s=window_s, afresh_at=afresh_at,
                        prior_mean=prior_mean, noise_window_s=noise_window_s)
    feed_recording(est, rec, (lambda u: progress(0.5 * u if smooth else u)) if progress else None)
    if est.run is None:
        raise ValueError(f"{path}: no MSS frames to filter" + (f" in {est.window_s} s" if est.window_s else ""))
    est.finish((lambda u: progress(0.5 + 0.5 * u)) if progress and smooth else None)
    return est.run
