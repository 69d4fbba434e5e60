"""The paper's interval method behind the one estimator interface (spec/estimator.py).

Not causal: it gathers the spans of each source it is fed and, at finish(), preprocesses the
whole of each, selects its near-steady intervals and calibrates them jointly (run.calibrated).
Its results are the batch dictionary (docs/method.md) and, per interval, its estimates in the
state table's parameter names (interval_values), which compare sets against the traces of the
recursive estimators.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..config.body import Body
from ..model.inertia import principal_axes
from ..serialise import json_safe
from ..spec.estimator import IntervalEstimate, Results
from ..telemetry.frames import Telemetry
from .run import calibrated, database_of


class IntervalMethod:
    """The batch calibration over the spans fed, one or more sources (recordings) jointly."""

    name = "batch"

    def __init__(self, body: Body, model: str | Path | None = None,
                 progress: Callable[[str], None] | None = None) -> None:
        self.body, self.model, self.say = body, model, progress or (lambda _s: None)
        self.spans: dict[str, list[Telemetry]] = {}
        self.result: dict | None = None

    def feed(self, span: Telemetry, source: str = "") -> None:
        """Gather a span of `source`."""
        self.spans.setdefault(source, []).append(span)

    def finish(self) -> None:
        """Preprocess and calibrate what was fed."""
        names = tuple(self.body.accel_names)
        sources = [(s, Telemetry.concat(spans, names)) for s, spans in self.spans.items()]
        passes, db, body = database_of(sources, self.body, self.say)
        r = calibrated(passes, db, body, list(self.spans), self.say, self.model)
        self.result = json_safe({k: v for k, v in r.items() if not k.startswith("_")})

    def results(self) -> Results:
        """The batch dictionary and each interval's estimates."""
        return results_of(self.result)


def results_of(result: dict) -> Results:
    """A batch dictionary (JSON-safe, as batch() returns it) as the estimator interface's Results."""
    return Results("batch", result, intervals=[
        IntervalEstimate(row["index"], row["source"], row["start_s"], row["end_s"], interval_values(result, row), row)
        for row in result["intervals"]])


def interval_values(b: dict, row: dict) -> dict[str, tuple[float, float]]:
    """The batch estimate (value, standard error) of every parameter it has at one interval: rate
    (the gyro mean less the fitted gyro bias), c.m. (the fitted c.m. curve at the interval's spin),
    bias and scale (Eq. 20's global coefficients), A/C, B/C and torque (the interval's inertia group)."""
    out: dict[str, tuple[float, float]] = {}
    if "rate_rad_s" in row:
        for i, c in enumerate("xyz"):
            out[f"rate_rad_s[{c}]"] = (row["rate_rad_s"][i], row["rate_sigma_rad_s"][i])
            out[f"cm_m[{c}]"] = (row["cm_curve_m"][i], row["cm_curve_sigma_m"][i])
    for n, a in b["accelerometers"].items():
        co = a["coefficients"]
        if co["bias"]["determined"] and co["bias"]["stderr"] is not None:
            out[f"accel_bias_m_s2.{n}"] = (co["bias"]["value"], co["bias"]["stderr"])
            out[f"accel_scale.{n}"] = (co["scale"]["value"], co["scale"]["stderr"])
    C = b["inertia"]["C_fixed_kg_m2"]
    for g in b["inertia"]["groups"]:
        # A group of one interval has no spread, so no standard error: not compared.
        if row["index"] not in g.get("interval_indices", []) or (g.get("intervals") or 0) < 2:
            continue
        pm, se = g.get("principal_moments_kg_m2"), g.get("principal_moments_stderr_kg_m2")
        if pm is not None and se is not None and min(se[:2]) > 0:
            out["inertia_ratios.A_over_C"] = (pm[0] / C, se[0] / C)
            out["inertia_ratios.B_over_C"] = (pm[1] / C, se[1] / C)
        if g.get("torque_N_m") is not None and g.get("J_kg_m2") is not None:
            Q = principal_axes(np.array(g["J_kg_m2"])).axes
            tau = Q @ np.array(g["torque_N_m"])
            # The group's spread over its intervals, as a standard error of their weighted mean.
            se_p = np.array(g["torque_std_N_m"]) / np.sqrt(max(g.get("effective_intervals", 1.0), 1.0))
            se_t = np.sqrt((Q ** 2) @ se_p ** 2)
            for i, c in enumerate("xyz"):
                if se_t[i] > 0:
                    out[f"torque_N_m[{c}]"] = (float(tau[i]), float(se_t[i]))
    return out
