"""Every pass length works: the chain simulate -> replay -> batch -> compare -> diagnose on a
0.25 h and a 2 h pass, through the CLI, with the JSON written and every page rendered (an
undetermined value as a dash, never "None" or a traceback). A 0.25 h pass is shorter than one
interval of the paper's method (three nutation periods of quiet data after the 500 s switch-on):
batch and compare say so in one line, and diagnose runs its EKF path alone. The 6 h pass is the
demo's and benchmarks/bench_pass_lengths.py's (minutes on 2 cores)."""

from __future__ import annotations

import re

import pytest

from pass_chain import pages, run_chain


@pytest.mark.slow
# The 2 h chain (36 s) is with the grids (python -m pytest -m grid); bench_pass_lengths runs 0.25, 2 and 6 h.
@pytest.mark.parametrize("hours", [0.25, pytest.param(2.0, marks=pytest.mark.grid)])
def test_the_chain_runs_on_every_pass_length(tmp_path, hours):
    res = run_chain(hours, tmp_path)
    assert list(res) == ["simulate", "replay", "batch", "compare", "diagnose"]
    too_short = ("batch", "compare") if hours < 0.5 else ()
    for name, r in res.items():
        assert "Traceback" not in r["stderr"]
        if name in too_short:
            assert r["code"] == 2
            err = r["stderr"].strip().splitlines()
            assert len(err) == 1 and "no usable near-steady interval" in err[0] and "left out: switch on" in err[0], err
        else:
            assert r["code"] == 0, f"{name} at {hours} h: {r['stderr']}"
    for name in ("batch", "compare", "diagnose"):
        if name not in too_short:
            assert "json" in res[name], f"{name} wrote no JSON"
            assert not res[name]["json"]["outputs"].get("render_errors"), res[name]["json"]["outputs"]
    if too_short:
        assert "the EKF path alone" in res["diagnose"]["json"]["note"]
    for page, text in pages(tmp_path).items():
        # "None." is the page's word for an empty list; a None anywhere else is an unrendered null
        assert not re.search(r"\bNone\b(?!\.$)", text, re.M), f"{page}: an unrendered value"
    assert len(pages(tmp_path)) == 3 - len(too_short)


def test_an_undetermined_detection_limit_prints_and_renders_as_a_dash(tmp_path, capsys, monkeypatch):
    """The 2 h case's crash, without its two minutes: a diagnosis whose limit is null, through the CLI's print and the page."""
    import streamest.api as api
    from streamest.cli import main
    from streamest.report.diagnose_report import markdown
    from streamest.outputs import undetermined_as_dash

    fake = {"intervals": 20, "found": [], "sources": ["p.mcap"],
            "before": {"residual_rms_m_s2": {"Y1": 8e-6}, "nis": {"Y1": 0.9}},
            "after": {"residual_rms_m_s2": {"Y1": 8e-6}, "nis": {"Y1": 0.9}},
            "ekf_path": {"detection_limit": {"accel_scale_quadratic": {"Y1": None}},
                         "realistic_magnitude": {"accel_scale_quadratic": 5e-4}}}
    monkeypatch.setattr(api, "diagnose", lambda *a, **k: fake)
    assert main(["diagnose", "p.mcap", "--quiet"]) == 0
    assert "detection limit of accel_scale_quadratic (realistic 5.0e-04): Y1 —" in capsys.readouterr().out
    assert "| accel_scale_quadratic | 5.0e-04 | — |" in markdown(undetermined_as_dash(fake))
