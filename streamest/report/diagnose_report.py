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
