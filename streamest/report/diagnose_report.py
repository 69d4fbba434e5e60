"""Tables of the diagnosis' report pages (workflows/diagnosis renders its pages with these)."""

from __future__ import annotations


def found_table(found: list[dict], path_column: bool, sensor_label: str = "sensor") -> list[str]:
    """The markdown rows of the findings: effect, sensor (or component), regressor, coefficient, sigma, evidence."""
    if not found:
        return ["Nothing significant."]
    head = (["path"] if path_column else []) + ["effect", sensor_label, "regressor", "coefficient", "sigma", "evidence"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * (len(head) - 3) + "---:|---:|---|"]
    for f in found:
        for s, c in f["coefficient"].items():
            cells = ([f["path"]] if path_column else []) + [f["effect"], s, f["regressor"], f"{c['value']:.4e}",
                                                            f"{c['sigma']:.2e}", f["evidence"]]
            rows.append("| " + " | ".join(cells) + " |")
        if "rotor" in f:
            ro = f["rotor"]
            rows += ["", f"Internal rotor on `{ro['channel']}`: J_r = {ro['inertia_kg_m2']:.4e} kg m^2 about "
                     f"[{', '.join(f'{v:+.4f}' for v in ro['axis'])}] (body axes).", ""]
    return rows


def unexplained_line(u: dict) -> str:
    """One line for an unexplained misfit: channel, how significant, and its signature."""
    sig = u.get("signature")
    if not isinstance(sig, dict):
        return f"{u['channel']}: {sig}"
    m = u.get("misfit") or {}
    parts = [f"misfit p = {m['p']:.1e}" if "p" in m else "",
             f"chi2/dof {m['chi2_per_dof']:.1f}" if "chi2_per_dof" in m else ""]
    if sig.get("spectrum_peak_period_s"):
        parts.append(f"spectrum peak {sig['spectrum_peak_period_s']:.0f} s "
                     f"({sig.get('spectrum_peak_per_revolution') or 0:.2f} per revolution)")
    if "per_revolution_1_amplitude" in sig:
        parts.append(f"once per revolution {sig['per_revolution_1_amplitude']:.1e} (R2 {sig['per_revolution_1_r2']:.2f})")
    if "when" in sig:
        parts.append(f"largest at {sig['when']['largest_minute_at_s']:.0f} s, quarters {sig['when']['quarters_share']}")
    if "quarters_share" in sig:
        parts.append(f"quarters {sig['quarters_share']}")
    if "lag1_autocorrelation" in sig:
        parts.append(f"neighbouring intervals' correlation {sig['lag1_autocorrelation']:+.2f}")
    a = sig.get("allan") or {}
    if a.get("slope") is not None:
        parts.append(f"Allan slope {a['slope']:+.2f} (white -0.5, random walk +0.5)")
    w = sig.get("random_walk") or {}
    if w.get("replicated"):
        parts.append(f"wanders on each half (p {w['halves_p'][0]:.0e}, {w['halves_p'][1]:.0e}): "
                     f"a random walk of {w['density_per_sqrt_s']:.1e} per sqrt(s)?")
    where = f" ({u['path']})" if u.get("path") else ""
    return f"{u['channel']}{where}: " + ", ".join(p for p in parts if p)


def tracer_finding(f: dict) -> dict:
    """A tracer finding in the diagnosis' `found` form (effect, sensors, coefficient table, evidence)."""
    z = f["z"]
    sigma = abs(f["coefficient"] / z) if z else float("nan")
    halves = ", ".join(f"{k} {v:+.1f}" for k, v in (f.get("halves_z") or {}).items())
    return {**f, "effect": f["term"], "sensor": f["channel"], "sensors": [f["channel"]],
            "regressor": f"{f['signal']}: {f['meaning']}",
            "coefficient": {f["channel"]: {"value": f["coefficient"], "sigma": sigma, "t": z}},
            "path": f"tracer:{f['path']}",
            "evidence": (f"{f['reading']} ({f['path']}): z = {z:+.1f} (calibrated by circular shifts), "
                         f"p = {f['p']:.1e} < {f['threshold_p']:.1e} (alpha / candidates x channels); "
                         f"replicated on each half (z {halves})")}
