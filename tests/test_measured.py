"""The EKF on measured data: the tumbling body of ../shared/measured/tumbling-body (not copied here).

Skipped, with the reason, where that folder is absent.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

import streamest

ROOT = Path(__file__).resolve().parents[1]
MEASURED = ROOT.parent / "shared" / "measured" / "tumbling-body"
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
    out = {}
    for log in LOGS:
        rec = streamest.import_csv(MEASURED / f"{log}.csv.gz", "tumbling_body", d / f"{log}.mcap")["output"]
        out[log] = {m: streamest.replay(rec, model=p) for m, p in (("rigid", RIGID), ("rotor", d / "rotor.toml"))}
    return truth, out


def test_replay_filters_the_free_flight_only(runs):
    truth, out = runs
    for log in LOGS:
        t = truth["logs"][log]
        n_free = (t["free_flight_end_s"] - t["free_flight_start_s"]) * t["sample_rate_hz"]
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
