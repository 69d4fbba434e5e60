"""The streaming EKF (ekf/): causal, with its smoother at the end of the pass (smooth=True)."""

from __future__ import annotations

from ..ekf.estimator import Ekf, for_recording
from ..spec.estimator import EstimatorSpec
from ..spec.model_file import load_model


def _open(body, model=None, *, source=None, smooth: bool = False, **options) -> Ekf:
    """The EKF for a recording (its free-flight window, its noise from the data where the model file
    says so), or for a live stream (no source)."""
    if source is not None:
        return for_recording(source, model, body, smooth=smooth, **options)
    return Ekf(body, load_model(body, model), smooth=smooth, **options)


ESTIMATOR = EstimatorSpec("ekf", "the streaming EKF: rate, c.m., biases, scale factors, inertia ratios, torque, "
                          "with the RTS smoother over the pass (smooth=True)", _open, causal=True,
                          traces=("ekf", "smoother"), options=("smooth", "window_s", "prior_mean"))
