"""The residual diagnosis on the EKF path (issue 7): an effect the batch intervals cannot see is
found, named, measured and added; the model file it writes is accepted by the EKF and the batch
path; and a CI-sized grid of seeds x effects scores detection and false alarms."""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest.workflows.diagnosis.paths import ekf_state as ekf_path
from streamest.workflows.diagnosis.model_file import declared, write_model

from model_text import filter_text, ideal_unit_filter


def test_model_file_adds_accel_and_gyro_effects(tmp_path, body):
    # Accel effects join accel_terms, gyro effects gyro_terms; the EKF's layout reads both.
    from streamest.spec.model_file import load_layout

    p = write_model(ideal_unit_filter(tmp_path), ["accel_misalignment", "gyro_scale"], tmp_path / "m.toml")
    assert declared(p)[-2:] == ["accel_misalignment", "gyro_scale"]
    L = load_layout(body, p)
    assert L.state_terms == ("accel_misalignment", "gyro_scale")
    # The built-in filter already carries both (a real unit's tilts and gyro scales): nothing to add.
    assert "accel_misalignment" not in ekf_path.candidates(None, body) and "gyro_scale" not in ekf_path.candidates(None, body)
    assert L.has("accel_term.accel_misalignment") and L.has("gyro_term.gyro_scale")
    # prior: 10x the registry's realistic magnitude
    assert np.allclose(L.initial_sigma[L.slices["gyro_term.gyro_scale"]], 1e-2)
    assert "accel_misalignment" not in ekf_path.candidates(p, body)


def test_unknown_term_in_model_file_is_named(tmp_path, body):
    from streamest.spec.model_file import load_layout

    p = tmp_path / "bad.toml"
    p.write_text(filter_text(gyro_terms=["gyro_tilt"]))
    with pytest.raises(ValueError, match="gyro_terms.*gyro_tilt"):
        load_layout(body, p)


@pytest.mark.grid  # a whole 3 h diagnosis (~55 s): the default run keeps its margin under 10 min
def test_tilted_axis_found_on_the_ekf_path(tmp_path):
    # A 3 mrad tilt of Y1's axis on a 3 h pass: the batch interval means cannot tell it from a
    # scale factor (both grow as spin^2); the EKF sees it through the nutation. Found on Y1 alone,
    # its coefficient within 3 sigma of the truth, and with it declared the EKF's scale factors
    # are consistent with the truth again.
    # On the ideal unit, with a filter that does not carry the tilts a real unit's filter does.
    path = tmp_path / "tilt.mcap"
    streamest.simulate("pass", path, hours=3.0, effects=["accel_misalignment:Y1=3e-3"], ideal=True)
    r = streamest.diagnose(path, tmp_path / "dg", model=ideal_unit_filter(tmp_path))
    ekf = [f for f in r["found"] if f["path"] == "ekf"]
    assert [(f["effect"], f["sensors"]) for f in ekf] == [("accel_misalignment", ["Y1"])], r["found"]
    c = ekf[0]["coefficient"]["Y1"]
    assert abs(c["z_truth"]) < 3, c
    assert "replicated on each half" in ekf[0]["evidence"]
    before, after = (r["ekf"][k]["truth_check_max_abs_z"] for k in ("before", "after"))
    assert before["accel_scale"] > 4 and after["accel_scale"] < 3, (before, after)
    # The model file is the EKF's and the batch path's.
    model = r["model_file"]
    assert "accel_misalignment" in declared(model)
    b = streamest.batch(path, model=model)
    me = b["model_effects"]
    assert me["declared"][-1] == "accel_misalignment" and set(me["accel_misalignment"]) == set(r["before"]["nis"]) - {"GX", "GY", "GZ"}
    assert (tmp_path / "dg" / "fig_ekf_accel_misalignment.png").stat().st_size > 10_000
    md = (tmp_path / "dg" / "report.md").read_text()
    assert "What this pass can reveal" in md and f"{c['value']:.4e}" in md


@pytest.mark.grid
def test_ci_grid_detects_and_keeps_false_alarms_low(tmp_path):
    # The CI-sized grid, as a campaign: two seeds of the clean pass and of a realistic 2 mrad tilt
    # of Y1 (above this pass's detection limit of ~1.3 mrad). benchmarks/campaign_diagnose.toml
    # is the full grid.
    # The ideal unit and a filter without the tilts (a real unit's default filter carries them).
    spec = tmp_path / "grid.toml"
    ideal_unit_filter(tmp_path)
    spec.write_text('[campaign]\nrun = "diagnose"\nscenarios = ["pass"]\nseeds = [1, 2]\nideal = true\n'
                    '[cases]\nclean = []\ntilt_Y1 = ["accel_misalignment:Y1=2e-3"]\n'
                    '[settings]\ndefault = { model = "ideal_unit_filter.toml" }\n')
    r = streamest.campaign(spec, tmp_path / "out", workers=2)
    assert r["tasks"]["failed"] == 0, r["aggregate"]["failed"]
    rates = r["aggregate"]["groups"]
    assert rates["pass clean"]["anything_added"] == 0, rates
    assert rates["pass tilt_Y1"]["found.accel_misalignment"] == 1.0, rates
    assert rates["pass tilt_Y1"]["within_3_sigma.accel_misalignment"] == 1.0
    assert rates["pass tilt_Y1"]["false_additions"] == 0
    assert rates["pass tilt_Y1"]["worst_rms_after_over_clean"] < 1.1
    # the detection limits the report gives are finite and per sensor
    lim = rates["pass clean"]["detection_limit"]["accel_misalignment"]
    assert len(lim) == 6 and all(np.isfinite(v) and v > 0 for v in lim.values())


@pytest.mark.slow
@pytest.mark.parametrize("spec, block_sensor", [("gyro_scale:GY=1e-2", "GY"), ("accel_scale_quadratic:X3=6e-2", "X3")])
def test_state_dependent_effects_are_estimated(tmp_path, spec, block_sensor):
    # Above the pass's detection limits (GY 5.5e-3, X3 1.7e-2; the realistic 1e-3 and 5e-4 are far
    # below them): the EKF with the effect in its state recovers it within 3 sigma, clearly nonzero.
    # The other gyro axes stay at zero; K2 on X3, 12 prior sigmas out, also pulls its pair X5
    # (X3 and X5 read the same a_p^2), so only the gyro case checks the others.
    from streamest.effects import parse_spec
    from streamest.telemetry.mcap_io import Recording

    path = tmp_path / "fx.mcap"
    streamest.simulate("pass", path, effects=[spec], ideal=True)
    e = parse_spec(spec)
    t = ekf_path.test_effect(path, ideal_unit_filter(tmp_path), e.name, Recording(path).body(), tmp_path)
    j = t.sensors.index(block_sensor)
    assert abs(t.value[j] - e.value) < 3 * t.sigma[j] and abs(t.z()[j]) > 5, (t.value[j], t.sigma[j])
    if e.name == "gyro_scale":
        others = [k for k in range(t.dof) if k != j]
        assert np.all(np.abs(t.z()[others]) < 4), t.z()


@pytest.mark.slow
def test_confounded_candidates_are_ranked_given_each_other(tmp_path):
    # A gyro scale error on the spin axis (GY, 1e-2: twice its limit) also looks like a tilt of the
    # spin-plane sensors: alone, both are significant. Given each other (one filter with both),
    # the tilt is explained (p 0.8 on seed 2) and the gyro scale is not (p ~1e-6).
    from streamest.telemetry.mcap_io import Recording

    path = tmp_path / "gs.mcap"
    streamest.simulate("pass", path, seed=2, effects=["gyro_scale:GY=1e-2"], ideal=True)
    given = ekf_path.joint_tests(path, ideal_unit_filter(tmp_path), ["accel_misalignment", "gyro_scale"],
                                 Recording(path).body(), tmp_path)
    assert given["gyro_scale"].p_value < 1e-4, given["gyro_scale"].chi2
    assert given["accel_misalignment"].p_value > 0.05, given["accel_misalignment"].chi2
    assert given["gyro_scale"].log_p < given["accel_misalignment"].log_p


@pytest.mark.grid  # 36 s; the diagnosis grid (bench_diagnose) has it on every seed
def test_once_per_revolution_heating_found_on_the_ekf_path(tmp_path):
    # A sun heating at 1e-5 m/s^2 on every sensor on a 3 h pass (limit ~4e-6 per sensor there):
    # the interval means average it out, the EKF regresses it on the revolution phase from the
    # dips and the gyros. Found on all six, within 3 sigma of the truth; not its quadrature
    # partner; the model file is the EKF's, and the batch path says it has no interval regressor.
    path = tmp_path / "sun.mcap"
    streamest.simulate("pass", path, hours=3.0, seed=3, effects=["accel_sun_heating=1e-5"])
    r = streamest.diagnose(path, tmp_path / "dg")
    assert [(f["effect"], f["path"]) for f in r["found"]] == [("accel_sun_heating", "ekf")], r["found"]
    c = r["found"][0]["coefficient"]
    assert sorted(r["found"][0]["sensors"]) == sorted(c) and len(c) == 6
    assert all(abs(v["z_truth"]) < 3 for v in c.values()), c
    rms0, rms1 = r["before"]["innovation_rms_m_s2"], r["after"]["innovation_rms_m_s2"]
    assert all(rms1[k] <= rms0[k] for k in rms0), (rms0, rms1)
    assert "accel_sun_heating" in declared(r["model_file"])
    b = streamest.batch(path, model=r["model_file"])
    assert b["model_effects"]["without_interval_regressor"] == ["accel_sun_heating"]
