"""The streamest command: thin over the API, JSON output, clear errors with exit status 2."""

from __future__ import annotations

import json

import pytest

from streamest.cli import main


def test_simulate_then_info_json(tmp_path, capsys):
    out = tmp_path / "s.mcap"
    assert main(["simulate", "--scenario", "steady", "--hours", "0.02", "--seed", "9",
                 "--effect", "accel_misalignment:X5=0.003", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "accel_misalignment=0.003 on X5" in text
    assert main(["info", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    span_s = d["duration_s"]  # the recording's length, not a timing of the test
    assert d["frames"] == 72 * 30 and span_s == 72.0 and d["has_truth"] is True
    assert d["topics"]["/mss/frames"] == {"count": 2160, "messages": 72, "rate_hz": 30.0, "kind": "MssFrames",
                                          "truth": False}
    assert d["gaps"] == []
    assert d["simulation"]["effects"]["accel_misalignment"]["sensor"] == "X5"
    assert main(["info", str(out)]) == 0
    assert "/mss/housekeeping" in capsys.readouterr().out


def test_list_effects(capsys):
    assert main(["simulate", "--list-effects"]) == 0
    text = capsys.readouterr().out
    for name in ("accel_bias_bus_voltage", "accel_scale_quadratic", "accel_thermal_lag",
                 "accel_misalignment", "gyro_scale", "leak_torque_time_varying"):
        assert name in text
    assert main(["simulate", "--list-effects", "--json"]) == 0
    assert {e["name"] for e in json.loads(capsys.readouterr().out)} >= {"gyro_scale"}


def test_errors_are_one_clear_line(tmp_path, capsys):
    assert main(["simulate", "--scenario", "nope", "-o", str(tmp_path / "x.mcap")]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    assert main(["simulate", "--effect", "gyro_scale:Q1", "-o", str(tmp_path / "x.mcap")]) == 2
    assert "unknown sensor 'Q1'" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap: file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a recording")
    assert main(["info", str(bad)]) == 2
    assert "bad.mcap: not an MCAP file" in capsys.readouterr().err


def test_truncated_info_warns(tmp_path, capsys, pass_recording):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(pass_recording.read_bytes()[:3_000_000])
    assert main(["info", str(cut), "--json"]) == 0
    captured = capsys.readouterr()
    d = json.loads(captured.out)
    assert d["complete"] is False and d["frames"] > 0
    assert "truncated recording" in captured.err


def test_demo_chain(tmp_path, capsys):
    assert main(["demo", "--hours", "0.5", "-o", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "[1/8] simulate" in text and "[2/8] summarise" in text and "spin plateaus" in text
    assert "[3/8] batch calibration" in text and "intervals" in text
    assert "[4/8] streaming EKF" in text and "A/C" in text
    assert "[5/8] recursive against batch" in text and "interval/parameter pairs" in text
    assert (tmp_path / "pass.mcap").is_file() and (tmp_path / "batch" / "report.txt").is_file()
    assert (tmp_path / ".gitignore").read_text().splitlines()[-1] == "*"  # git never offers its outputs
    assert (tmp_path / "compare" / "report.md").is_file()
    assert "[6/8] diagnose" in text
    assert "[7/8] campaign" in text and "inside its 95 % bounds on" in text
    assert (tmp_path / "campaign" / "report.md").is_file() and (tmp_path / "campaign" / "spec.toml").is_file()
    assert "[8/8] live" in text and "estimates equal replay's within 0.0e+00" in text and "bad CRC" in text
    assert (tmp_path / "live.mcap").is_file()
    # the front page: every step with its numbers, what they mean, and the figures
    page = (tmp_path / "index.html").read_text()
    summary = (tmp_path / "summary.txt").read_text()
    for title in ("Simulate a pass", "Batch calibration", "Streaming EKF and smoother", "Recursive against batch",
                  "Diagnose", "Campaign", "Live monitor"):
        assert f"<h2>{title}</h2>" in page and f"== {title}" in summary
    assert "mean NIS" in summary and "NEES inside its 95 % bounds" in summary and "<img src=" in page
    assert f"open {tmp_path / 'index.html'} first" in text
    _check_page_in_browser(tmp_path / "index.html")


def _check_page_in_browser(path):
    """The demo page loads in headless Chromium with every figure decoded (where .ci/run installed it)."""
    import shutil

    chromium = shutil.which("chromium")
    pw = pytest.importorskip("playwright.sync_api", reason="playwright is not installed") if chromium else None
    if pw is None:
        return
    with pw.sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu",
                                                              "--disable-background-networking"])
        page = b.new_page()
        page.goto(path.resolve().as_uri())
        images = page.eval_on_selector_all("img", "imgs => imgs.map(i => i.complete && i.naturalWidth > 0)")
        sections = page.eval_on_selector_all("section h2", "hs => hs.map(h => h.textContent)")
        b.close()
    assert images and all(images), "a figure did not load"
    assert "Diagnose" in sections and len(sections) == 9  # the eight steps and the total


def test_replay_progress_covers_the_summary_and_the_recording(steady_recording, tmp_path):
    """The bar rises monotonically and reaches 100 % only when the estimate recording is written."""
    import streamest

    seen: list = []
    out = tmp_path / "est.mcap"

    def progress(frac: float) -> None:
        seen.append((frac, out.exists()))

    streamest.replay(steady_recording, out, smooth=True, progress=progress)
    fracs = [f for f, _ in seen]
    assert fracs == sorted(fracs) and fracs[-1] == 1.0 and 0.7 in fracs
    assert not any(done for f, done in seen if f < 1.0), "100 % before the recording was in place"
