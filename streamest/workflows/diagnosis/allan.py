"""The overlapping Allan deviation of a residual (NIST SP 1065, Eq. 11), for the tracer's slope test.

Written here rather than taken from allantools, whose install brings pytest and numpydoc into
every user's environment; `tests/test_allan.py` holds it to allantools' oadev (a test extra).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class AllanDeviation(NamedTuple):
    """The overlapping Allan deviation at the averaging times the data allow."""

    tau_s: np.ndarray  # averaging times, whole multiples m of the sample interval
    adev: np.ndarray  # deviation at each tau, in the residual's unit
    n: np.ndarray  # second differences averaged at each tau


def overlapping_adev(rate_series: np.ndarray, dt_s: float, taus_s: np.ndarray) -> AllanDeviation:
    """Overlapping Allan deviation of a rate-like series sampled every dt_s, at taus_s rounded to whole samples."""
    x = np.asarray(rate_series, float)
    finite = np.flatnonzero(np.isfinite(x))
    x = x[finite[0]:finite[-1] + 1] if finite.size else x[:0]  # leading and trailing gaps trimmed
    # The phase (the running integral) starts at 0, so that len(phase) = len(x) + 1.
    phase = np.concatenate([[0.0], np.cumsum(x - np.nanmean(x) if x.size else x) * dt_s])
    m = np.unique(np.round(np.asarray(taus_s, float) / dt_s))
    m = m[(m > 0) & (m < len(phase))].astype(np.int64)
    tau, dev, n = [], [], []
    for mj in m:
        d = phase[2 * mj:] - 2 * phase[mj:len(phase) - mj] + phase[:len(phase) - 2 * mj]
        if len(d) <= 1:  # one second difference is no deviation
            continue
        tau.append(mj * dt_s)
        dev.append(np.sqrt(np.sum(d * d) / (2.0 * len(d))) / (mj * dt_s))
        n.append(len(d))
    return AllanDeviation(np.array(tau), np.array(dev), np.array(n, dtype=np.int64))
