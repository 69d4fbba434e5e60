"""Results as strict JSON: one converter for every product that writes or sends results."""

from __future__ import annotations

import numpy as np


def json_safe(x):
    """The results with NaN and infinities as null (strict JSON), numpy scalars and arrays as Python numbers and lists."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
