"""The estimators by name: every module of this package declares one, under its module's name
(ESTIMATOR = spec.estimator.EstimatorSpec("<module name>", ...)).

    from streamest import estimators
    estimators.names()                        # ('batch', 'ekf', ...)
    res = estimators.run("ekf", [path])       # spec.estimator.Results
    est = estimators.get("ekf").open(body)    # to feed it yourself (the live monitor's way)

A new estimator is one module here (and its test); the workflows that take estimators by name
(compare --estimator, regress cases' kind) then use it as they are.
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache
from pathlib import Path
from typing import Callable

from ..config.body import Body
from ..spec.estimator import EstimatorSpec, Results, feed_recording
from ..telemetry.mcap_io import Recording

__all__ = ["get", "names", "run", "EstimatorSpec", "Results"]


def names() -> tuple[str, ...]:
    """The estimators' names: the modules of this package (nothing is imported to list them)."""
    return tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")))


@lru_cache(maxsize=None)
def get(name: str) -> EstimatorSpec:
    """An estimator by name (its module, imported on first use); a ValueError naming the known ones otherwise."""
    if name not in names():
        raise ValueError(f"unknown estimator {name!r}; known: {', '.join(names())}")
    spec = getattr(importlib.import_module(f"{__name__}.{name}"), "ESTIMATOR", None)
    if not isinstance(spec, EstimatorSpec) or spec.name != name:
        raise ImportError(f"streamest/estimators/{name}.py must declare ESTIMATOR = EstimatorSpec({name!r}, ...)")
    return spec


def run(name: str, recordings: list[str | Path], body: Body | None = None, model: str | Path | None = None,
        progress: Callable[[float], None] | None = None, **options) -> Results:
    """Open an estimator, feed it the recordings chunk by chunk, finish: its Results.

    A causal estimator runs over one recording at a time (its state is one pass's); a batch one
    takes them jointly. body: the first recording's own unless given."""
    spec = get(name)
    paths = [str(p) for p in recordings]
    if not paths:
        raise ValueError(f"estimator {name!r}: no recording given")
    if spec.causal and len(paths) > 1:
        raise ValueError(f"estimator {name!r} follows one recording at a time; got {len(paths)}")
    recs = [Recording(p) for p in paths]
    body = body or recs[0].body()
    est = spec.open(body, model, source=recs[0], **options)
    for k, rec in enumerate(recs):
        feed_recording(est, rec, (lambda u, k=k: progress((k + u) / len(recs))) if progress else None)
    est.finish()
    return est.results()
