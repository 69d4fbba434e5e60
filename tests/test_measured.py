"""The EKF on measured data: the tumbling body of ../shared/measured/tumbling-body (not copied here).

Skipped, with the reason, where that folder is absent.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

import streamest
from streamest.preprocess.free_flight import RELEASE_S
from streamest.workflows.diagnosis.model_file import write_model

ROOT = Path(__file__).resolve().parents[1]
# The measured logs stay where they are (never copied here); STREAMEST_MEASURED points elsewhere.
MEASURED = Path(os.environ.get("STREAMEST_MEASURED", ROOT.parent / "shared" / "measured" / "tumbling-body"))
RIGID = ROOT / "config" / "filter_tumbling.toml"
pytestmark = pytest.mark.skipif(not MEASURED.is_dir(), reason=f"measured tumbling-body data not found at {MEASURED}")
LOGS = ("final_calibration__device_only__LOG00119", "final_calibration__device_only__LOG00120")
ROTOR = '\n[rotor]\nchannel = "flywheel_rad_s"\naxis = [0.0, 0.0, -1.0]\ninertia_kg_m2 = {j}\n'


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Each device-only log imported and replayed with the rigid model and with the flywheel's momentum."""
    d = tmp_path_factory.mktemp("measured")
    truth = tomllib.loads((MEASURED / "truth.toml").read_text())
    j_fw = truth["calibration"]["final_calibration"]["repo_procedure_estimate"]["flywheel_inertia_kg_m2"]
    (d / "rotor.toml").write_text(RIGID.read_text() + ROTOR.format(j=j_fw))
    write_model(RIGID, ["internal_rotor:flywheel_rad_s"], d / "rotor_k.toml")  # k in the state, prior 3e-6
    models = (("rigid", RIGID), ("rotor", d / "rotor.toml"), ("rotor_k", d / "rotor_k.toml"))
    out = {}
    for log in LOGS:
        rec = streamest.import_csv(MEASURED / f"{log}.csv.gz", "tumbling_body", d / f"{log}.mcap")["output"]
        out[log] = {m: streamest.replay(rec, model=p) for m, p in models}
    return truth, out


def test_replay_filters_the_free_flight_only(runs):
    # The dataset's own free flight, less the release's RELEASE_S (both logs run to their last frame).
    truth, out = runs
    for log in LOGS:
        t = truth["logs"][log]
        n_free = (t["free_flight_end_s"] - t["free_flight_start_s"] - RELEASE_S) * t["sample_rate_hz"]
        assert abs(out[log]["rotor"]["frames"] - n_free) < 10, (out[log]["rotor"]["frames"], n_free)


def test_imu_offset_repeats_and_agrees_with_the_dataset(runs):
    # Acceptance (issue 8): the device-only throws' IMU-to-c.m. offset repeats within 1 mm and agrees
    # with truth.toml's calibrate.py estimate within 2 mm. The EKF's own 1-sigma is 0.1-0.3 mm.
    truth, out = runs
    ref = np.array(truth["calibration"]["final_calibration"]["repo_procedure_estimate"]["device_cm_from_imu_m"])
    cm = np.array([out[log]["rotor"]["final"]["cm_m"]["value"] for log in LOGS])
    sig = np.array([out[log]["rotor"]["final"]["cm_m"]["sigma"] for log in LOGS])
    assert np.all(sig < 1e-3), sig
    assert np.max(np.abs(cm[0] - cm[1])) < 1e-3, cm
    assert np.max(np.abs(cm - ref)) < 2e-3, (cm, ref)


def test_flywheel_momentum_makes_the_filter_consistent(runs):
    # Without the flywheel, the spin-up's reaction is a torque the rigid model has no place for:
    # the gyros' innovations and NIS grow several-fold and the gate rejects many updates. With
    # h = J_fw w_fw along -z the NIS of every sensor is near 1 (vibration measured, ekf/noise.py).
    _, out = runs
    for log in LOGS:
        rigid, rotor = out[log]["rigid"], out[log]["rotor"]
        for s in ("GX", "GY", "GZ"):
            assert rotor["innovation_rms"][s] < 0.5 * rigid["innovation_rms"][s], (log, s)
        assert all(0.2 < v < 3.0 for v in rotor["nis"].values()), (log, rotor["nis"])
        assert sum(rotor["rejected"].values()) < 0.3 * sum(rigid["rejected"].values()), log


def test_flywheel_inertia_and_axis_from_the_throw(runs):
    # With k = J_r axis in the state (prior 3e-6 per component, zero mean), the throw alone gives
    # the flywheel's momentum per unit speed: the dataset's calibrate.py finds J_r = 1.69e-6 over
    # its calibration set, and takes the axis as -z. Tolerances: 10 % and 1 degree (the EKF's
    # sigma is 0.3 %; the board's mounting and the eRPM scale are not known better).
    truth, out = runs
    j_ref = truth["calibration"]["final_calibration"]["repo_procedure_estimate"]["flywheel_inertia_kg_m2"]
    for log in LOGS:
        k = np.array(out[log]["rotor_k"]["final"]["rotor_momentum_kg_m2"]["value"])
        j_r = np.linalg.norm(k)
        assert abs(j_r / j_ref - 1.0) < 0.10, (log, j_r)
        assert np.degrees(np.arccos(-k[2] / j_r)) < 1.0, (log, k)


@pytest.mark.parametrize("log, runs_in_flight", [("final_calibration__device_only__LOG00119", True),
                                                  ("prelim_tests__mavlab_config_b__LOG00100", False)])
def test_diagnosis_traces_the_residual_to_the_flywheel(tmp_path, log, runs_in_flight):
    # From the rigid model: the loop must find the flywheel channel among its candidates (the
    # registry's state effects and an internal rotor on each auxiliary channel), add it, and the
    # filter must be more consistent after. LOG00100's flight ends before its flywheel starts:
    # there the rotor must not be added.
    rec = streamest.import_csv(MEASURED / f"{log}.csv.gz", "tumbling_body", tmp_path / "m.mcap")["output"]
    r = streamest.diagnose(rec, tmp_path / "dg", model=RIGID)
    rotors = [f for f in r["found"] if f["effect"] == "internal_rotor:flywheel_rad_s"]
    assert bool(rotors) == runs_in_flight, r["found"]
    assert (tmp_path / "dg" / "report.md").is_file() and (tmp_path / "dg" / "model.toml").is_file()
    if runs_in_flight:
        ro = rotors[0]["rotor"]
        assert "z" in rotors[0]["sensor"] and abs(ro["inertia_kg_m2"] / 1.69e-6 - 1) < 0.1, ro
        assert np.mean(list(r["after"]["nis"].values())) < 0.2 * np.mean(list(r["before"]["nis"].values()))
        for s in ("AX", "AY", "AZ"):
            assert r["after"]["residual_rms_m_s2"][s] < r["before"]["residual_rms_m_s2"][s]
        # The model file it wrote is one the EKF takes: the same result again from it.
        again = streamest.replay(rec, model=tmp_path / "dg" / "model.toml")
        assert again["nis"] == pytest.approx(r["after"]["nis"])


def _imported(tmp_path, logs):
    return [streamest.import_csv(MEASURED / f"{log}.csv.gz", "tumbling_body", tmp_path / f"{log}.mcap")["output"]
            for log in logs]


def test_tumbling_report_on_the_final_calibration_set(tmp_path):
    # Two device-only and two proof-body throws: the device offset meets issue 8's acceptance
    # (repeat within 1 mm, the dataset's estimate within 2 mm). J_r, calibrated on the proof body
    # with the batch fit, agrees with the dataset's calibrate.py 1.69e-6 within 5 % (theirs is an
    # estimate too) and reproduces the proof body's diagonal within 10 %; the EKF's within 30 %.
    logs = LOGS + ("final_calibration__proof_body__LOG00122", "final_calibration__proof_body__LOG00124")
    r = streamest.tumbling_report(_imported(tmp_path, logs), MEASURED / "truth.toml", tmp_path / "rep")
    dev = r["configs"]["final_calibration__device_only"]["imu_offset_from_cm_m"]
    truth = tomllib.loads((MEASURED / "truth.toml").read_text())
    ref = truth["calibration"]["final_calibration"]["repo_procedure_estimate"]
    assert max(dev["spread_max_minus_min"]) < 1e-3
    assert np.max(np.abs(-np.array(dev["mean"]) - ref["device_cm_from_imu_m"])) < 2e-3
    batch, ekf = r["calibration"]["batch"]["final_calibration"], r["calibration"]["ekf"]["final_calibration"]
    assert abs(batch["flywheel_inertia_kg_m2"] / ref["flywheel_inertia_kg_m2"] - 1) < 0.05, batch
    assert max(abs(e) for e in batch["proof_body_reproduced_diag_error"]) < 0.10, batch
    assert abs(ekf["flywheel_inertia_kg_m2"] / ref["flywheel_inertia_kg_m2"] - 1) < 0.30, ekf
    assert (tmp_path / "rep" / "tumbling_report.md").read_text().startswith("# Tumbling body")


def test_object_inertia_of_a_grid_configuration(tmp_path):
    # Acceptance (issue 8): an object's diagonal within 10 % of truth.toml (the authors: 2-9 %).
    # The empty grid: calibrated on the prelim set (one device throw the filter follows, the
    # three proof-body throws), the device removed from its four throws, batch path.
    logs = ("prelim_calibration__device_only__LOG00097", "prelim_calibration__proof_body__LOG00070_Calibr_NewMotor_1",
            "prelim_calibration__proof_body__LOG00071_Calibr_NewMotor_2",
            "prelim_calibration__proof_body__LOG00072_Calibr_NewMotor_3") + tuple(
        f"prelim_tests__config_empty__LOG{n:05d}" for n in (114, 115, 116, 117))
    r = streamest.tumbling_report(_imported(tmp_path, logs), MEASURED / "truth.toml")
    o = r["objects"]["batch"]["prelim_tests__config_empty"]
    assert max(abs(e) for e in o["diag_error"]) < 0.10, o["diag_error"]
    assert o["principal_axes_error_deg"] < 5.0, o["principal_axes_error_deg"]
