"""The recursive-against-batch report: rendered, its figures written, its tables the JSON's numbers."""

from __future__ import annotations

import json

import numpy as np

import streamest


def test_compare_report_renders_and_agrees(pass_recording, tmp_path):
    out = tmp_path / "cmp"
    r = streamest.compare(pass_recording, out)
    c = r["consistency"]
    # EKF and batch agree within 3 combined sigma on at least 95 % of the pairs (issue 6).
    assert c["pairs"] >= 40 and c["fraction_within_3sigma"] >= 0.95, c
    for f in r["outputs"]["figures"]:
        assert (out / f.split("/")[-1]).stat().st_size > 10_000
    assert {p.split("/")[-1] for p in r["outputs"]["figures"]} == {
        "fig_rate_cm.png", "fig_bias_scale.png", "fig_inertia_torque.png", "fig_differences.png"}
    saved = json.loads((out / "compare.json").read_text())
    assert saved["consistency"] == c
    md = (out / "report.md").read_text()
    assert f"{c['within_3sigma']} of {c['pairs']} ({c['fraction_within_3sigma'] * 100:.1f} %)" in md
    for g, v in c["by_parameter"].items():
        assert f"| {g} | {v['pairs']} | {v['within_3sigma']} | {v['fraction_within_3sigma']:.3f} |" in md
    row = r["intervals"][0]
    e = row["params"]["inertia_ratios.A_over_C"]
    assert f"{e['ekf']['value']:.4f} +- {e['ekf']['sigma']:.1e}" in md
    assert f"{e['z_ekf_batch']:+.2f}" in md
    # z is the difference over the combined sigma, as documented.
    assert np.isclose(e["z_ekf_batch"], (e["ekf"]["value"] - e["batch"]["value"])
                      / np.hypot(e["ekf"]["sigma"], e["batch"]["sigma"]))
    # Simulated data: errors against the truth for all three estimators.
    assert set(r["nees"]) == {"batch", "ekf", "smoother"}
    assert set(e["error"]) == {"batch", "ekf", "smoother"}
