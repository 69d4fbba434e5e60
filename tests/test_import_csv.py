"""CSV import: the column map, the free-flight detector, bad input, and two measured logs."""

from __future__ import annotations

import gzip
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

import streamest
from streamest import cli
from streamest.model.kinematics import specific_force
from streamest.preprocess.free_flight import FreeFlightError, detect_free_flight
from streamest.telemetry.csv_import import CsvImportError
from streamest.telemetry.mcap_io import Recording

ROOT = Path(__file__).resolve().parents[1]
BODY = ROOT / "config" / "tumbling_body.toml"
# The measured logs stay where they are (never copied here); STREAMEST_MEASURED points elsewhere.
MEASURED = Path(os.environ.get("STREAMEST_MEASURED", ROOT.parent / "shared" / "measured" / "tumbling-body"))
LSB = 9.81 / 2048
HEADER = "time_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,flywheel_rad_s,time_us"


def _throw(seed: int = 1, fs: float = 4032.0):
    """A synthetic throw: 0.5 s at rest (1 g), 0.2 s of a hand's swing, 0.6 s free, a catch."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(1.6 * fs)) / fs
    r = np.array([-0.011, -0.0017, -0.009])  # the triad from the c.m., m
    t0, t1 = 0.7, 1.3
    ramp = np.clip((t - 0.5) / 0.2, 0.0, 1.0)[:, None]
    w = ramp * np.array([3.0, -8.0, 15.0]) + (t > t0)[:, None] * np.column_stack(
        [2.0 * np.sin(9.0 * (t - t0)), 1.5 * np.cos(7.0 * (t - t0)) - 1.5, 0.0 * t])
    f = specific_force(r[None], np.zeros(3), w, np.gradient(w, t, axis=0))[:, 0, :]
    hand = np.where((t < t0) | (t > t1), 1.0, 0.0)[:, None] * np.array([0.0, 0.0, 9.81])
    hand += ((t > 0.5) & (t < t0))[:, None] * np.array([6.0, -4.0, 3.0])  # the push of the throw
    f_meas = np.round((f + hand + rng.normal(0, 0.3, f.shape)) / LSB) * LSB
    w_meas = np.round((w + rng.normal(0, 0.01, w.shape)) * 1e3) / 1e3
    return t, w_meas, f_meas, r, (t0, t1)


def _write_csv(path: Path, t, w, f, fly=None) -> Path:
    fly = np.zeros(len(t)) if fly is None else fly
    rows = [f"{ti:.6f},{a:.7f},{b:.7f},{c:.7f},{x:.6f},{y:.6f},{z:.6f},{v:.5f},{int(round(ti * 1e6)) + 1000}"
                     for ti, (a, b, c), (x, y, z), v in zip(t, w, f, fly)]
    with gzip.open(path, "wt") as fh:
        fh.write(HEADER + "\n" + "\n".join(rows) + "\n")
    return path


def test_detector_finds_a_synthetic_free_flight():
    # Tolerances from the setup: the window's edges within 5 ms (the 40 Hz low-pass spreads a step
    # over ~4 ms), the lever arm within 0.1 mm (0.3 m/s^2 noise over 2400 samples at 10-20 rad/s).
    t, w, f, r, (t0, t1) = _throw()
    ff = detect_free_flight(t, w, f)
    assert abs(ff.start_s - t0) < 5e-3 and abs(ff.end_s - t1) < 5e-3, (ff.start_s, ff.end_s)
    assert ff.end_reason == "residual above threshold"
    assert np.max(np.abs(ff.lever_arm_m - r)) < 1e-4, ff.lever_arm_m
    assert ff.residual_rms_m_s2 < 1.0


def test_detector_says_why_when_there_is_no_flight():
    t = np.arange(4000) / 4000.0
    with pytest.raises(FreeFlightError, match="seed_rate_rad_s"):
        detect_free_flight(t, np.zeros((4000, 3)), np.tile([0.0, 0.0, 9.81], (4000, 1)))


def test_import_round_trip_and_window(tmp_path):
    t, w, f, _r, (t0, t1) = _throw(2)
    fly = np.where((t > 0.8) & (t < 1.1), 1300.0, 220.0)
    log = _write_csv(tmp_path / "throw.csv.gz", t, w, f, fly)
    res = streamest.import_csv(log, BODY, tmp_path / "throw.mcap")
    assert res["rows"] == len(t) and res["gaps"] == 0 and res["aux"] == {"flywheel_rad_s": "flywheel_rad_s"}
    assert abs(res["free_flight"]["start_s"] - t0) < 5e-3
    rec = Recording(tmp_path / "throw.mcap")
    assert rec.body().accel_names == ("AX", "AY", "AZ")
    tel = rec.read()
    # Exactly what the CSV held: times from the integer microseconds, counts on the 9.81/2048 grid.
    assert np.array_equal(tel.frames.t_ns, np.round(t * 1e6).astype(np.int64) * 1000)
    assert np.allclose(tel.frames.accel_counts * LSB, f, atol=1e-6, rtol=0)
    assert np.allclose(tel.frames.gyro_rad_s, w, atol=1e-6)
    ev = [e for e in tel.events if e.kind == "free_flight"]
    assert len(ev) == 1 and abs(ev[0].t_s - res["free_flight"]["start_s"]) < 1e-9
    aux = rec.read_series(["/aux/channels"])[0]["/aux/channels"]
    assert aux.accel_names == ("flywheel_rad_s",) and np.array_equal(aux.value[:, 0], fly.astype(np.float32))
    assert rec.metadata("streamest.import")["sha256"] == res["sha256"]
    given = streamest.import_csv(log, "tumbling_body", tmp_path / "given.mcap", window_s=(0.75, 1.2))
    assert given["free_flight"]["source"] == "given (window_s)"
    window_length_s = Recording(tmp_path / "given.mcap").read().events[0].duration_s  # the event's, not a timing
    assert window_length_s == pytest.approx(0.45)


@pytest.mark.parametrize("edit, message", [
    (lambda ls: [ls[0].replace("acc_y_m_s2", "acc_q")] + ls[1:], "no column 'acc_y_m_s2'"),
    (lambda ls: ls[:5] + [ls[5].replace(ls[5].split(",")[4], "abc", 1)] + ls[6:], "line 6, column 'acc_x_m_s2'"),
    (lambda ls: ls[:9] + [ls[8]] + ls[10:], "line 10, column 'time_us': time does not increase"),
    (lambda ls: ls[:7] + [",".join(ls[7].split(",")[:5])] + ls[8:], "line 8: 5 fields, the header has 9"),
    (lambda ls: ls[:3] + [ls[3].replace(ls[3].split(",")[6], "1.234567", 1)] + ls[4:], "off the grid"),
])
def test_bad_input_is_named(tmp_path, edit, message):
    t, w, f, _r, _ = _throw(3)
    good = tmp_path / "good.csv.gz"
    _write_csv(good, t[:3000], w[:3000], f[:3000])
    lines = gzip.open(good, "rt").read().splitlines()
    bad = tmp_path / "bad.csv.gz"
    bad.write_bytes(gzip.compress(("\n".join(edit(lines)) + "\n").encode()))
    with pytest.raises((CsvImportError, ValueError), match=message):
        streamest.import_csv(bad, BODY, tmp_path / "bad.mcap")
    assert cli.main(["import-csv", str(bad), "--body", str(BODY), "-o", str(tmp_path / "bad2.mcap")]) == 2


def test_column_map_is_checked_against_the_body(tmp_path):
    text = BODY.read_text().replace('GZ = "gyro_z_rad_s"', 'GQ = "gyro_z_rad_s"')
    (tmp_path / "b.toml").write_text(text)
    t, w, f, _r, _ = _throw(4)
    log = _write_csv(tmp_path / "x.csv.gz", t, w, f)
    with pytest.raises(ValueError, match="GZ"):
        streamest.import_csv(log, tmp_path / "b.toml", tmp_path / "x.mcap")
    # A log sampled at another rate than the body's is refused (a wrong time unit, or body).
    with pytest.raises(CsvImportError, match="sample_rate_hz"):
        streamest.import_csv(_write_csv(tmp_path / "slow.csv.gz", t[::4] * 4, w[::4], f[::4]), BODY, tmp_path / "s.mcap")


# -- the measured logs (../shared/measured/tumbling-body; not copied into the project) ---------------
needs_measured = pytest.mark.skipif(not MEASURED.is_dir(),
                                    reason=f"measured tumbling-body data not found at {MEASURED}")


@needs_measured
@pytest.mark.parametrize("log", ["final_calibration__device_only__LOG00119", "prelim_tests__mavlab_config_b__LOG00100"])
def test_measured_free_flight_matches_the_dataset(tmp_path, log):
    # The dataset's own detector (truth.toml free_flight_*_s) uses the same criterion; within one
    # millisecond (4 samples) here, 0.7 ms at worst over all 33 logs. LOG00100's flight ends in an
    # impact, before its flywheel starts; LOG00119's at the end of the log.
    truth = tomllib.loads((MEASURED / "truth.toml").read_text())["logs"][log]
    res = streamest.import_csv(MEASURED / f"{log}.csv.gz", BODY, tmp_path / "m.mcap")
    ff = res["free_flight"]
    assert abs(ff["start_s"] - truth["free_flight_start_s"]) < 1e-3
    assert abs(ff["end_s"] - truth["free_flight_end_s"]) < 1e-3
    assert ff["end_reason"].startswith("end of log") == truth["free_flight_end_reason"].startswith("end of log")
    assert np.max(np.abs(np.array(ff["lever_arm_m"]) - truth["detector_fit_p_imu_from_cm_m"])) < 5e-4
    assert res["rows"] == truth["n_rows"] and res["gaps"] == truth["dropped_frame_gaps"]
    rec = Recording(tmp_path / "m.mcap")
    assert len(rec.read().frames) == truth["n_rows"]
    fly = rec.read_series(["/aux/channels"])[0]["/aux/channels"].value[:, 0]
    assert fly.max() == pytest.approx(truth["max_flywheel_rad_s"], rel=1e-6)
