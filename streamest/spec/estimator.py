"""What an estimator is, whatever it estimates with: feed it spans of telemetry, finish, read its results.

    est = spec.open(body, model)        # an EstimatorSpec from streamest.estimators (the registry)
    for span in recording.spans():
        est.feed(span)                  # causal estimators act on each span; batch ones gather them
    est.finish()
    res = est.results()                 # Results: the estimator's JSON summary, its traces, its intervals

One interface, so that a new estimator is one module (streamest/estimators/<name>.py, declaring
ESTIMATOR = EstimatorSpec(...)) and its test, and the workflows that take estimators by name
(compare, regress) use it as they are. Parameters are named as the state table names its elements
(spec/model_file.py): rate_rad_s[x], cm_m[y], accel_bias_m_s2.Y1, inertia_ratios.A_over_C,
torque_N_m[z], ...; a trace or an interval carries the ones it estimates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from ..telemetry.frames import Telemetry
from ..telemetry.mcap_io import Recording


@dataclass(frozen=True)
class Trace:
    """One estimate over time: at t_s (K,), value and sigma (K, P) of the named parameters (P,);
    prior_sigma (P,), where the estimator has a prior, tells what it has not yet observed."""

    t_s: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    names: tuple[str, ...]
    prior_sigma: np.ndarray | None = None

    def index(self, name: str) -> int:
        """The column of a parameter, -1 if the trace does not carry it."""
        return self.names.index(name) if name in self.names else -1

    def mean_over(self, name: str, t0_s: float, t1_s: float) -> tuple[float, float] | None:
        """(mean value, mean sigma) of a parameter over [t0, t1], None where the trace has no sample
        there or no such parameter. The estimates are strongly correlated in time, so averaging does
        not shrink the sigma."""
        j = self.index(name)
        if j < 0:
            return None
        s = (self.t_s >= t0_s) & (self.t_s <= t1_s)
        if not s.any():
            return None
        return float(self.value[s, j].mean()), float(self.sigma[s, j].mean())


@dataclass
class IntervalEstimate:
    """One interval's estimate of an interval estimator: where it is, and per parameter (value, sigma)."""

    index: int
    source: str
    start_s: float
    end_s: float
    values: dict[str, tuple[float, float]]
    row: dict = field(default_factory=dict)  # the estimator's own description of the interval (its JSON row)


@dataclass
class Results:
    """What an estimator gives: its JSON-ready summary, its traces by label, its intervals."""

    estimator: str
    summary: dict
    traces: dict[str, Trace] = field(default_factory=dict)
    intervals: list[IntervalEstimate] = field(default_factory=list)
    state: object = None  # the estimator's own end state (an EkfRun), for callers that go further with it


class Estimator(Protocol):
    """An estimator over one stream of telemetry (a recording, a link)."""

    name: str

    def feed(self, span: Telemetry, source: str = "") -> None:
        """Take the next span of telemetry (from `source`: a recording's path or a link's name)."""

    def finish(self) -> None:
        """The end of the telemetry: estimate what is held back."""

    def results(self) -> Results:
        """The estimates (after finish)."""


def feed_recording(est: Estimator, rec: Recording, progress: Callable[[float], None] | None = None) -> None:
    """Feed an estimator a recording's telemetry chunk by chunk (truth topics never), with the fraction of
    the recording's time fed so far."""
    end_ns = max((c.end_ns for c in rec.chunks), default=1)
    start_ns = min((c.start_ns for c in rec.chunks), default=0)
    for _i, span in rec.chunk_spans():
        if progress and len(span.frames):
            progress(min(1.0, (int(span.frames.t_ns[-1]) - start_ns) / max(end_ns - start_ns, 1)))
        est.feed(span, str(rec.path))


@dataclass(frozen=True)
class EstimatorSpec:
    """An estimator of the registry: its name, what it is, how to open one, and whether it is causal
    (acts on each span as it arrives, as the live monitor needs) or needs the whole pass.

    open(body, model=None, *, source=None, **options): body and model file (None: the one the body
    names); source, the recording it will be fed from, where the estimator tunes itself on the data
    before filtering (the EKF's noise = "from_data")."""

    name: str
    doc: str
    open: Callable[..., Estimator]
    causal: bool
    traces: tuple[str, ...] = ()  # the labels of its traces
    options: tuple[str, ...] = ()  # the keyword options open() takes beyond body, model and source
