"""Measured logs the shared set does not hold: variants made from it (tests/log_variants.py) at
other sample rates with jittered intervals, cut short, and reports that lose a throw or lack a
calibration set (issue 22). Skipped, with the reason, where ../shared/measured is absent.
"""

from __future__ import annotations

import os
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import log_variants as V
import streamest
from streamest.ekf.output import mean_nis
from streamest.ekf.replay import replay
from streamest.workflows.diagnosis import fit_check as ekf_only
from streamest.workflows.diagnosis import verify
from streamest.workflows.diagnosis.model_file import write_model
from streamest.workflows import tumbling
from streamest.telemetry.csv_import import CsvRateWarning
from streamest.telemetry.mcap_io import Recording

ROOT = Path(__file__).resolve().parents[1]
MEASURED = Path(os.environ.get("STREAMEST_MEASURED", ROOT.parent / "shared" / "measured" / "tumbling-body"))
pytestmark = pytest.mark.skipif(not MEASURED.is_dir(), reason=f"measured tumbling-body data not found at {MEASURED}")
ROTOR = "internal_rotor:flywheel_rad_s"
DEVICE = "final_calibration__device_only__LOG00119"


def _import(tmp_path: Path, csv: Path, name: str) -> str:
    return streamest.import_csv(csv, "tumbling_body", tmp_path / f"{name}.mcap")["output"]


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    """LOG00119 as shared: its import and its diagnosis (the flywheel found, the c.m. after)."""
    d = tmp_path_factory.mktemp("orig")
    info = streamest.import_csv(MEASURED / f"{DEVICE}.csv.gz", "tumbling_body", d / "o.mcap")
    return info, streamest.diagnose(info["output"], workers=1)


@pytest.mark.parametrize("rate_hz, seed", [(4237.0, 2), (4444.0, 3)])
def test_a_log_at_another_rate_with_jittered_intervals(tmp_path, original, rate_hz, seed):
    # The rates and interval spread of the throws the shared set lacks (4237-4444 Hz, intervals
    # 193-283 us): imported at the log's own rate, with a warning, never refused. The recording
    # says its model, so diagnose needs no --model. Tolerances: the flight's edges within 5 ms
    # (20 samples: the detector's threshold crossing moves by a few samples on other samples);
    # the c.m. within 0.5 mm, about 3 of its sigmas (0.07-0.14 mm): measured 0.04-0.21 mm.
    info0, dg0 = original
    csv = V.resample(MEASURED / f"{DEVICE}.csv.gz", tmp_path / f"{DEVICE}.csv.gz", rate_hz, jitter=0.2, seed=seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        info = streamest.import_csv(csv, "tumbling_body", tmp_path / "r.mcap")
    assert any(issubclass(w.category, CsvRateWarning) and "own rate" in str(w.message) for w in caught)
    assert abs(info["sample_rate_hz"] / rate_hz - 1) < 0.01 and info["dt_s_max"] / info["dt_s_min"] > 1.3
    assert Recording(info["output"]).body().sample_rate_hz == pytest.approx(info["sample_rate_hz"])
    for edge in ("start_s", "end_s"):
        assert abs(info["free_flight"][edge] - info0["free_flight"][edge]) < 5e-3, (edge, info["free_flight"])
    dg = streamest.diagnose(info["output"], workers=1)
    assert dg["found"][0]["effect"] == ROTOR, dg["found"]
    assert ekf_only.mean_nis(dg["ekf"]["after"]) < ekf_only.mean_nis(dg["ekf"]["before"])
    cm, cm0 = (np.array(d["ekf"]["after"]["final"]["cm_m"]["value"]) for d in (dg, dg0))
    assert np.max(np.abs(cm - cm0)) < 5e-4, (cm, cm0)


def test_replay_and_diagnose_take_the_model_the_recording_names(tmp_path, original):
    info, dg = original
    assert Recording(info["output"]).body().filter_model == "filter_tumbling.toml"
    assert streamest.replay(info["output"])["nis"] == streamest.replay(
        info["output"], model=ROOT / "config" / "filter_tumbling.toml")["nis"]
    assert dg["found"][0]["effect"] == ROTOR


def test_the_flywheel_is_tried_first(tmp_path):
    # LOG00102: the full candidate pool first took K2 in place of part of the flywheel
    # (docs/method.md); with the rotor tried alone first, the rotor comes first.
    rec = _import(tmp_path, MEASURED / "prelim_tests__config_b__LOG00102.csv.gz", "b")
    dg = streamest.diagnose(rec, workers=1)
    assert dg["found"][0]["effect"] == ROTOR, dg["found"]
    assert ekf_only.mean_nis(dg["ekf"]["after"]) <= ekf_only.mean_nis(dg["ekf"]["before"])


def test_a_log_cut_in_flight_imports_and_reports_what_it_cannot_explain(tmp_path, original):
    # Cut 0.45 s after release, the flywheel driven for about 0.2 s: the rotor is found (the rigid
    # model gates out a third of the updates, and its accepted innovations alone looked smaller),
    # the NIS falls, and every sensor whose NIS stays above 3 is listed as unexplained, never
    # dropped in silence (LOG00129: GZ stays at about 4, its noise measured without the braking).
    # Cut 0.3 s after release, the flywheel has only started and idled: its start from rest
    # (0 to 210 rad/s, read late by the ESC: preprocess/rotor_speed.py) alone gives k, within 10 %
    # of the whole throw's.
    for log, cut_s in (("final_calibration__device_only__LOG00129", 0.45), (DEVICE, 0.3)):
        start_s = (original[0] if log == DEVICE else streamest.import_csv(
            MEASURED / f"{log}.csv.gz", "tumbling_body", tmp_path / "whole.mcap"))["free_flight"]["start_s"]
        csv = V.cut(MEASURED / f"{log}.csv.gz", tmp_path / f"cut{cut_s}.csv.gz", start_s + cut_s)
        info = streamest.import_csv(csv, "tumbling_body", tmp_path / f"cut{cut_s}.mcap")
        assert info["free_flight"]["end_reason"] == "end of log"
        dg = streamest.diagnose(info["output"], tmp_path / f"dg{cut_s}", workers=1)
        assert ekf_only.mean_nis(dg["ekf"]["after"]) <= ekf_only.mean_nis(dg["ekf"]["before"])
        assert [f["effect"] for f in dg["found"]][:1] == [ROTOR], dg["found"]
        high = {n for n, v in dg["ekf"]["after"]["nis"].items() if v > ekf_only.UNEXPLAINED_NIS}
        assert {u["channel"] for u in dg["unexplained"]} == high
        if log != DEVICE:
            assert high and "## Unexplained" in (tmp_path / f"dg{cut_s}" / "report.md").read_text()
        else:
            whole = next(f["rotor"]["inertia_kg_m2"] for f in original[1]["found"] if f["effect"] == ROTOR)
            assert abs(dg["found"][0]["rotor"]["inertia_kg_m2"] / whole - 1) < 0.1, (dg["found"][0]["rotor"], whole)


def test_a_model_that_fits_worse_is_never_kept(tmp_path, original, monkeypatch):
    # Whatever the loop found, a model file that fits worse than the one before loses it.
    info, _ = original
    real = verify.estimates

    def spoiled(path, model):
        e = real(path, model)
        if model is not None and "model_step" in str(model):  # a model file with a finding
            e["nis"] = {k: 1e6 for k in e["nis"]}  # above any NIS the rigid model gives
        return e

    monkeypatch.setattr(verify, "estimates", spoiled)
    dg = streamest.diagnose(info["output"], tmp_path / "dg", workers=1)
    assert dg["found"] == [] and dg["ekf_model_effects"] == []
    assert dg["refused"][0]["effect"] == ROTOR and "raises the mean NIS" in dg["refused"][0]["reason"]
    assert dg["ekf"]["after"]["nis"] == dg["ekf"]["before"]["nis"]
    model = tomllib.loads((tmp_path / "dg" / "model.toml").read_text())
    assert "rotor" not in model and "rotor_momentum_kg_m2" not in model["state"]["blocks"]


FINAL = ("final_calibration__device_only__LOG00119", "final_calibration__device_only__LOG00120",
         "final_calibration__proof_body__LOG00122", "final_calibration__proof_body__LOG00124")
EMPTY = ("prelim_tests__config_empty__LOG00114", "prelim_tests__config_empty__LOG00115")


def test_one_bad_throw_never_stops_the_report(tmp_path, monkeypatch):
    # A throw on which the EKF diverges on every pass is left out with its reason; the report
    # goes on with the rest. With only the final calibration set, the prelim tests' object is
    # calibrated on it (truth.toml names the prelim set, absent here) instead of giving no object:
    # within 15 % (the prelim flywheel's J_r differs from the final's by 6 %, its eRPM poles).
    recs = [_import(tmp_path, MEASURED / f"{log}.csv.gz", log) for log in FINAL + EMPTY]
    real = tumbling.replay_iterated
    bad = Path(recs[-1]).stem

    def diverges_on_one(rec, model, *args):
        if Path(rec).stem == bad:
            raise FloatingPointError(f"{rec}: the EKF diverges on this throw")
        return real(rec, model, *args)

    monkeypatch.setattr(tumbling, "replay_iterated", diverges_on_one)
    r = streamest.tumbling_report(recs, MEASURED / "truth.toml", tmp_path / "rep")
    assert [d["log"] for d in r["left_out"]] == [bad] and "diverges" in r["left_out"][0]["reason"]
    o = r["objects"]["batch"]["prelim_tests__config_empty"]
    assert o["calibration_set"] == "final_calibration" and o["throws"] == 1
    assert max(abs(e) for e in o["diag_error"]) < 0.15, o["diag_error"]
    assert bad in (tmp_path / "rep" / "tumbling_report.md").read_text()
    truth = tomllib.loads((MEASURED / "truth.toml").read_text())
    assert truth["configs"]["prelim_tests__config_empty"]["calibration_set"] == "prelim_calibration"


PRELIM = ("prelim_calibration__device_only__LOG00096", "prelim_calibration__device_only__LOG00097",
          "prelim_calibration__proof_body__LOG00070_Calibr_NewMotor_1",
          "prelim_calibration__proof_body__LOG00071_Calibr_NewMotor_2",
          "prelim_calibration__proof_body__LOG00072_Calibr_NewMotor_3")
CONFIG_C = tuple(f"prelim_tests__config_c__LOG0010{i}" for i in (6, 7, 8, 9))


def test_the_ekf_object_of_the_heaviest_grid_body(tmp_path):
    # config_c (16 blocks, 20 times the device's inertia), calibrated on the prelim set. Over the
    # whole detected window (the hand's release needs 70 rad/s^2 x C of torque in the first 50
    # ms) LOG00106 and LOG00107 came out 33 and 16 % above the batch fit; with the release margin
    # each throw's EKF G is within 1.1-5.7 % of the batch fit's (max over the diagonal).
    # Tolerances: 10 % per throw (the two estimators' own errors, a few % each); the object within
    # 10 % and its axes within 3 degrees (the acceptance lines; the dataset's authors report 2-9 %
    # and 2-3 degrees). Measured: 6.2 % and 1.6 degrees.
    recs = [Path(_import(tmp_path, MEASURED / f"{log}.csv.gz", log)) for log in PRELIM + CONFIG_C]
    model = write_model(ROOT / "config" / "filter_tumbling.toml", [ROTOR], tmp_path / "m.toml")
    heavy = [t for t in tumbling.run_throws(recs, model, lambda _s: None) if t.config == "config_c"]
    assert len(heavy) == 4 and all(t.followed and t.scaled for t in heavy)
    for t in heavy:
        off = np.max(np.abs(np.diag(tumbling._g(t)) / np.diag(t.G_batch) - 1))
        assert off < 0.10, (t.log, off)
    r = streamest.tumbling_report(recs, MEASURED / "truth.toml")
    o = r["objects"]["ekf"]["prelim_tests__config_c"]
    assert o["throws"] == 4 and max(abs(e) for e in o["diag_error"]) < 0.10, o["diag_error"]
    assert o["principal_axes_error_deg"] < 3.0, o["principal_axes_error_deg"]


def test_the_ekf_weights_each_element_by_its_own_sigma(tmp_path, original):
    # g_sigma carries the filter's covariance of (A/C, B/C, axes, k) to G = J / |k|: it matches
    # the spread of G over draws from that covariance (2000 draws: the sigma of a sigma is
    # 1.6 %; tolerance 10 %), and on the slow prelim proof-body throw LOG00071, turning mostly
    # about z, xx and yy are the poorly fixed elements the J_r fit must weigh down.
    info, _ = original
    model = write_model(ROOT / "config" / "filter_tumbling.toml", [ROTOR], tmp_path / "m.toml")
    run = replay(info["output"], model)
    body = Recording(info["output"]).body()
    sig = tumbling.g_sigma(run, body)
    L = run.model.layout
    blocks = ("inertia_ratios", "inertia_axes_rad", "rotor_momentum_kg_m2")
    idx = np.concatenate([np.arange(L.slices[b].start, L.slices[b].stop) for b in blocks])
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(run.x[idx], run.P[np.ix_(idx, idx)], 2000)
    G = []
    for d in draws:
        x = run.x.copy()
        x[idx] = d
        G.append(np.diag(tumbling._inertia(x[L.slices["inertia_ratios"]], x[L.slices["inertia_axes_rad"]], body))
                 / np.linalg.norm(x[L.slices["rotor_momentum_kg_m2"]]))
    np.testing.assert_allclose(np.diag(sig), np.std(G, axis=0), rtol=0.10)
    recs = [_import(tmp_path, MEASURED / f"{log}.csv.gz", log) for log in PRELIM[:2] + PRELIM[3:4]]
    slow = tumbling.run_throws([Path(r) for r in recs], model, lambda _s: None)[-1]
    rel = np.diag(slow.G_sigma) / np.abs(np.diag(tumbling._g(slow)))
    assert rel[0] > 3 * rel[2] and rel[1] > 3 * rel[2], rel


def test_the_speed_channel_lag_is_there_on_throws_it_was_not_chosen_on(tmp_path):
    # The ESC's eRPM lags the flywheel by about one commutation (body speed_lag_rad, chosen on the
    # final calibration set's device throws). On other throws (a prelim device throw, a grid
    # object) the batch fit's residual and the EKF's NIS are both lower with it than without.
    import dataclasses
    from streamest.config.builtin import builtin_path
    from streamest.interval_method.throw_fit import fit_throw

    model = write_model(builtin_path(tumbling.RIGID_MODEL), [ROTOR], tmp_path / "flywheel.toml")
    for log in ("prelim_calibration__device_only__LOG00097", "prelim_tests__config_b__LOG00103"):
        rec = _import(tmp_path, MEASURED / f"{log}.csv.gz", log)
        body = Recording(rec).body()
        lag = body.rotors["flywheel_rad_s"]
        assert lag.speed_lag_rad > 0
        none = dataclasses.replace(body, rotors={"flywheel_rad_s": dataclasses.replace(lag, speed_lag_rad=0.0)})
        nis, rms = [], []
        for b in (body, none):
            run = replay(rec, model, b)
            nis.append(float(np.mean(mean_nis(run.stats))))
            k = run.x[run.model.layout.slices["rotor_momentum_kg_m2"]]
            rms.append(fit_throw(rec, "flywheel_rad_s", k, body=b).residual_rms_rad_s2)
        assert nis[0] < nis[1] and rms[0] < rms[1], (log, nis, rms)
