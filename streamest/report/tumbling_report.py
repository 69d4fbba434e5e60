"""The tumbling-body report's page: tumbling_report.json and tumbling_report.md, from workflows/tumbling.py's results."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..outputs import write_report
from ..serialise import json_safe
from ..workflows.tumbling import ESTIMATORS, NIS_GATE, REJECTED_GATE, ROTOR


def markdown(r: dict) -> str:
    """The report page."""
    L = ["# Tumbling body: offsets and inertia from the EKF with the flywheel in its state", "",
         f"Model file: `{Path(r['model']).name}` (the rigid model with `{ROTOR}` added). Procedure: "
         "streamest/report/tumbling.py; the masses and the proof body's tensor are its inputs, the grid "
         "objects' tensors only score it.", "", "## IMU offset from the c.m., per configuration (mm)", "",
         "| configuration | throws | mean | spread (max - min) | mean NIS |", "|---|---:|---|---|---:|"]
    for k, c in r["configs"].items():
        o = c["imu_offset_from_cm_m"]
        L.append(f"| {k} | {len(c['throws'])} | " + ", ".join(f"{1e3 * v:.2f}" for v in o["mean"]) + " | "
                 + ", ".join(f"{1e3 * v:.2f}" for v in o["spread_max_minus_min"]) + f" | {c['nis_mean']:.2f} |")
    if r.get("left_out"):
        L += ["", "Left out (the filter could not be run on them): " + "; ".join(
            f"{d['log']}: {d['reason']}" for d in r["left_out"])]
    L += ["", "## The whole body's inertia, per configuration (about its c.m., IMU axes; 1e-6 kg m^2)", "",
          "Batch: Euler's equations by least squares over the window (interval_method/throw_fit.py); EKF: the "
          "filter's tensor. Spread: max - min over the throws, of the mean.", "",
          "| configuration | batch diagonal | spread | EKF diagonal | spread |", "|---|---|---|---|---|"]
    for k, c in r["configs"].items():
        if "body_inertia_kg_m2" in c:
            cells = []
            for est in ESTIMATORS:
                J = c["body_inertia_kg_m2"].get(est)
                cells += ["-", "-"] if J is None else [
                    ", ".join(f"{1e6 * v:.1f}" for v in np.diag(J)),
                    ", ".join(f"{100 * v:.0f} %" for v in c["body_inertia_diag_spread_fraction"][est])]
            L.append(f"| {k} | " + " | ".join(cells) + " |")
    for est in ESTIMATORS:
        L += ["", f"## Calibration (flywheel inertia, device): {est}", "",
              "| set | J_r (kg m^2) | dataset's J_r | device c.m. from the IMU (mm) | dataset's | device diag (kg m^2) | dataset's | proof body reproduced (diag error) |",
              "|---|---:|---:|---|---|---|---|---|"]
        for k, c in r["calibration"][est].items():
            d = c["dataset_estimate"]
            L.append(f"| {k} | {c['flywheel_inertia_kg_m2']:.3e} | {d['flywheel_inertia_kg_m2']:.3e} | "
                     + ", ".join(f"{1e3 * v:.2f}" for v in c["device_cm_from_imu_m"]) + " | "
                     + ", ".join(f"{1e3 * v:.2f}" for v in d["device_cm_from_imu_m"]) + " | "
                     + ", ".join(f"{v:.3e}" for v in np.diag(c["device_inertia_kg_m2"])) + " | "
                     + ", ".join(f"{v:.3e}" for v in np.diag(d["device_inertia_kg_m2"])) + " | "
                     + ", ".join(f"{100 * v:+.1f} %" for v in c["proof_body_reproduced_diag_error"]) + " |")
        for k, c in r["calibration"][est].items():
            if c["not_followed"]:
                L.append(f"\n{k}: not used (mean NIS above {NIS_GATE} or over {100 * REJECTED_GATE:.0f} % of the "
                         f"updates gated out): {', '.join(c['not_followed'])}")
    L += ["", "## Objects (device removed), against truth.toml", "", f"Beside: {r['authors']}.", "",
          "| configuration | calibrated on | throws | batch: diag error (xx, yy, zz) | principal axes (deg) | EKF: diag error | principal axes (deg) |",
          "|---|---|---:|---|---:|---|---:|"]
    for k in sorted(set(r["objects"]["batch"]) | set(r["objects"]["ekf"])):
        first = r["objects"]["batch"].get(k) or r["objects"]["ekf"][k]
        row = [k, first.get("calibration_set", "-"), str(first["throws"])]
        for est in ESTIMATORS:
            o = r["objects"][est].get(k)
            row += ["-", "-"] if o is None else [", ".join(f"{100 * v:+.1f} %" for v in o["diag_error"]),
                                                 f"{o['principal_axes_error_deg']:.1f}"]
        L.append("| " + " | ".join(row) + " |")
    return "\n".join(L) + "\n"


def write(r: dict, output_dir: str | Path) -> dict:
    """tumbling_report.json and tumbling_report.md in output_dir: the JSON-ready results with their outputs."""
    od = Path(output_dir)
    od.mkdir(parents=True, exist_ok=True)
    return write_report(od, json_safe(r), "tumbling_report.json", {"tumbling_report.md": markdown})
