"""The paper's interval method (interval_method/): the whole pass, near-steady intervals, Eqs. 18 and 20."""

from __future__ import annotations

from ..interval_method.estimator import IntervalMethod
from ..spec.estimator import EstimatorSpec


def _open(body, model=None, *, source=None, progress=None) -> IntervalMethod:
    """The batch calibration of what it is fed (source is not needed: it sees the whole pass anyway)."""
    return IntervalMethod(body, model, progress)


ESTIMATOR = EstimatorSpec("batch", "the paper's batch calibration: near-steady intervals, Eq. 18, Eq. 20, inertia "
                          "and torque from the nutation (Eqs. 5-15), leak", _open, causal=False,
                          options=("progress",))
