"""diagnose(): the batch-path loop over one or more recordings, scored against the truth where present."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Callable


from ..config.body import Body
from ..interval_method.run import database
from ..telemetry.mcap_io import Recording
from . import loop


def _truth_effects(paths) -> dict:
    md = Recording(paths[0]).metadata("streamest.simulation") or {}
    return md.get("effects", {}) if md else {}


def diagnose(paths: list[str | Path], body: Body | None = None, progress: Callable[[str], None] | None = None,
             alpha: float = loop.ALPHA) -> dict:
    """Find, name and add the effects the Eq. 20 model lacks; before/after residuals; truth scoring."""
    say = progress or (lambda _s: None)
    _passes, db, body = database([str(p) for p in paths], body, say)
    say(f"{len(db)} intervals; the loop on the batch residuals")
    r = loop.run(db, body, alpha)
    names = body.accel_names
    out = {
        "sources": [str(p) for p in paths],
        "intervals": r.intervals,
        "found": [],
        "tried": r.tried,
        "before": {"residual_rms_m_s2": dict(zip(names, r.before.residual_std_per_accel_m_s2.tolist())),
                   "residual_std_m_s2": r.before.residual_std_m_s2},
        "after": {"residual_rms_m_s2": dict(zip(names, r.after.residual_std_per_accel_m_s2.tolist())),
                  "residual_std_m_s2": r.after.residual_std_m_s2},
    }
    truth = _truth_effects(paths) if Recording(paths[0]).has_truth else None
    for f in r.found:
        d = asdict(f)
        d["coefficient"] = {s: d["coefficient"][s] for s in f.sensors}
        d["all_sensors"] = asdict(f)["coefficient"]
        d["evidence"] = (f"F = {f.F:.1f}, p = {f.p_value:.1e} < {f.threshold_p:.1e} (alpha / candidates); residual "
                         f"sum of squares down {f.rss_drop_fraction * 100:.1f} %; replicated on even and odd intervals "
                         f"(t {', '.join(f'{k} {v:+.1f}' for k, v in f.halves_t.items())})")
        if truth is not None:
            t = truth.get(f.effect) if f.effect else None
            if t is not None:
                sensor = t.get("sensor")
                d["truth"] = {"effect": f.effect, "sensor": sensor, "value": t["value"]}
                for s in f.sensors:
                    if sensor in (None, s):
                        c = d["coefficient"][s]
                        c["z_truth"] = (c["value"] - t["value"]) / c["sigma"]
        out["found"].append(d)
    if truth is not None:
        out["truth_effects"] = truth
    return out
