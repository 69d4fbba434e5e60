"""The demo page's sentences are made from the numbers they explain (issue 39): a sentence and its
number cannot disagree, and a step without numbers gets sentences that claim none."""

from streamest.report.demo_page import explain


def _replay(filtered, smoothed):
    return {"replay": {"truth_check": {"rate_rad_s": {"z": [0.4, -1.2, 0.3]}},
                       "smoothed": {"truth_check": {"filtered": {"rate_rms_error_rad_s": [filtered, 1e-5, 1e-5]},
                                                    "smoothed": {"rate_rms_error_rad_s": [smoothed, 1e-5, 1e-5]}}}}}


def test_the_smoother_sentence_follows_its_numbers():
    same = " ".join(explain("replay", _replay(2.4e-4, 2.4e-4)))
    assert "2.4e-04" in same and "about as close" in same and "times closer" not in same
    closer = " ".join(explain("replay", _replay(6.0e-4, 2.0e-4)))
    assert "3.0 times closer" in closer
    assert "largest |z| against the truth: 1.2" in closer and "below 3" in closer


def test_the_campaign_sentence_computes_the_chance_of_its_count():
    def camp(inside, n):
        return {"campaign": {"aggregate": {"groups": {"steady": {"tasks": n, "nees": {"pass_rate": inside / n}}}}}}

    two = " ".join(explain("campaign", camp(2, 4)))
    # P(at most 2 of 4 inside at 95 %) = 1 - 0.95^4 - 4 * 0.95^3 * 0.05 = 0.014: not within chance
    assert "2 of 4 seeds" in two and "probability 0.01" in two and "unlikely by chance" in two
    three = " ".join(explain("campaign", camp(3, 4)))
    assert "3 of 4 seeds" in three and "probability 0.19" in three and "within chance" in three


def test_the_withheld_time_per_firing_is_computed():
    res = {"simulate": {"frames": 648000, "realtime_factor": 400.0, "firings": 2},
           "replay": {"frames": 648000, "withheld": {"Y1": 3600, "Z2": 3600, "GX": 0},
                      "accepted": {"Y1": 61200, "Z2": 61200, "GX": 64800}, "rejected": {"Y1": 0, "Z2": 0, "GX": 0}}}
    text = " ".join(explain("simulate", res))
    # 3600 of 64800 updates over 21600 s: 1200 s withheld in all, 600 s per firing
    assert "2 manoeuvres" in text and "about 600 s per firing" in text


def test_a_step_without_its_numbers_claims_none():
    for key in ("simulate", "replay", "campaign"):
        text = " ".join(explain(key, {key: {"error": "no data"}}))
        assert text and "times closer" not in text and "per firing" not in text


def test_the_gaps_sentence_counts_the_recordings_gaps():
    gaps = [{"duration_s": 8.0}, {"duration_s": 20.0}, {"duration_s": 2.0}]
    text = " ".join(explain("summarise", {"summarise": {"gaps": gaps}}))
    assert "3 stretch(es) without telemetry, 30 s in all" in text


def test_a_long_step_of_a_first_run_is_never_silent():
    import time

    from streamest.api import _demo_step

    said, ticks = [], []
    res = _demo_step("replay", said.append, lambda: time.sleep(0.35) or {"ok": 1}, ticks.append, tick_s=0.1)
    assert res == {"ok": 1} and len(ticks) >= 2 and all("replay:" in t and "so far" in t for t in ticks)
    assert said[-1].strip().startswith("(replay:")


def test_figures_open_full_size(tmp_path):
    from streamest.report.demo_page import write

    (tmp_path / "batch").mkdir()
    (tmp_path / "batch" / "residuals.png").write_bytes(b"png")
    write(tmp_path, {"batch": ["intervals: 3"]}, {"batch": "batch"}, {})
    page = (tmp_path / "index.html").read_text()
    assert '<a href="batch/residuals.png"' in page and '<img src="batch/residuals.png"' in page
