"""The torque path of the residual diagnosis (issue 7): a torque law the model lacks (the leak's
torque growing with time) is found in the spin-axis torques per interval, measured within its
noise, written to the model file as a known torque, and accepted by the EKF and the batch path;
clean data adds nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import streamest
from streamest.config.tables import ConfigError
from streamest.workflows.diagnosis.paths import torque_law as torque_path
from streamest.workflows.diagnosis.model_file import write_model
from streamest.ekf import models
from streamest.spec.model_file import load_model
from streamest.ekf.state import initial_state
from streamest.preprocess.model_inputs import ModelInputs
from streamest.interval_method.run import database
from streamest.interval_method.spin_torque import fit_law, spin_torques, base_columns
from streamest import effects as fx
from streamest.telemetry.frames import Event, Series, Telemetry
from streamest.telemetry.mcap_io import Recording

EFFECT = "leak_torque_time_varying"

# 3 h with tank B opened at 50 min, and spin plateaus on either side of it: the intervals before
# the opening pin the constant, so the leak's torque per bar and a torque growing since the
# opening are told apart; the plateaus keep the spin from being a function of time (with one
# plateau the leak's own spin-up makes |Omega| a stand-in for the time since the opening).
SCENARIO = """
name = "leak_test"
description = "Spin plateaus; tank B opened at 50 min (the leak's force and torque from then on)."
seed = 3
hpt_bar = 0.0

[[pass]]
start_s = 0.0
duration_h = 3.0
spin_rad_s = 0.2
nutation_rad_s = 1.5e-3

[[pass.manoeuvre]]
t_s = 1500.0
spin_to_rad_s = 0.3

[[pass.manoeuvre]]
t_s = 5400.0
spin_to_rad_s = 0.15

[[pass.manoeuvre]]
t_s = 8100.0
spin_to_rad_s = 0.35

[[tank_open]]
t_s = 3000.0
name = "B"
hpt_bar = 440.0
"""


@pytest.fixture(scope="module")
def leak_passes(tmp_path_factory):
    """The scenario clean and with the effect at the registry's realistic magnitude (seed 4 both)."""
    d = tmp_path_factory.mktemp("tq")
    (d / "leak.toml").write_text(SCENARIO)
    out = {}
    for name, eff in (("clean", []), ("effect", [EFFECT])):
        streamest.simulate(d / "leak.toml", d / f"{name}.mcap", seed=4, effects=eff)
        out[name] = d / f"{name}.mcap"
    return out


def _run(path):
    passes, db, body = database([path], None, lambda s: None)
    return torque_path.run(passes, db, body), (passes, db, body)


def test_spin_torque_sigmas_match_their_scatter(leak_passes):
    # The standard errors come from the rate fit alone; on clean data the law's chi2 per dof is
    # then near 1 (dof ~ 20: 1 +- 0.3 at 1 sigma; 0.4-1.8 holds it beyond 2 sigma).
    _p, db, body = database([leak_passes["clean"]], None, lambda s: None)
    st = spin_torques(db, body.preflight_inertia_kg_m2, body.sample_rate_hz)
    law = fit_law(st, base_columns(db))
    assert "hpt" in law.names and law.dof >= 10
    assert 0.4 < law.rss / law.dof < 1.8, law.rss / law.dof


def test_torque_growing_with_time_is_found_and_measured(leak_passes, tmp_path):
    r, _ = _run(leak_passes["effect"])
    assert [f["effect"] for f in r.found] == [EFFECT]
    c = r.found[0]["coefficient"][torque_path.SENSOR]
    truth = Recording(leak_passes["effect"]).metadata("streamest.simulation")["effects"][EFFECT]["value"]
    assert abs(c["value"] - truth) < 3 * c["sigma"], (c, truth)
    assert c["sigma"] < 0.1 * truth  # a realistic magnitude is well above what the pass resolves
    assert r.after.residual_rms_N_m < 0.5 * r.before.residual_rms_N_m
    assert r.leak_onset_s == 3000.0  # from the tank_open event, not from the simulation
    lim = torque_path.detection_limits(r)
    assert 0 < lim[EFFECT] < abs(fx.get(EFFECT).default)
    from streamest.report.diagnose_report import torque_figures

    plots = [{"candidate": f["candidate"], "x": r.pool[f["candidate"]].values, "before": r.before.residual_N_m,
              "after": r.after.residual_N_m, "effect": f["effect"], "regressor": f["regressor"]} for f in r.found]
    figs = torque_figures(plots, tmp_path)  # the report's residual against regressor, before and after
    assert [Path(f).name for f in figs] == [f"fig_torque_{EFFECT}.png"] and Path(figs[0]).stat().st_size > 5000


def test_clean_torques_add_nothing(leak_passes):
    r, _ = _run(leak_passes["clean"])
    assert r.found == []
    assert r.after.residual_rms_N_m == r.before.residual_rms_N_m


def test_model_file_carries_the_torque_law_to_ekf_and_batch(leak_passes, tmp_path, body):
    out = write_model(None, [], tmp_path / "model.toml", None, {EFFECT: 2.1e-5})
    fm = load_model(body, out)
    assert fm.known_torque == ((EFFECT, 2.1e-5),)
    # The batch path re-estimates the declared law, beside the leak's torque per bar.
    b = streamest.batch(leak_passes["effect"], model=out)
    law = b["leak"]["spin_torque_law"]
    assert law["declared"] == [EFFECT]
    truth = Recording(leak_passes["effect"]).metadata("streamest.simulation")["effects"][EFFECT]["value"]
    c = law["coefficients"][EFFECT]
    assert abs(c["value"] - truth) < 3 * c["sigma"]
    # The EKF replays with it (the torque state drifts by the known law).
    s = streamest.replay(leak_passes["effect"], model=out)
    assert s["frames"] > 0 and abs(s["truth_check"]["torque_N_m"]["z"][1]) < 3


def test_known_torque_rejects_a_non_torque_effect(tmp_path, body):
    bad = write_model(None, [], tmp_path / "m.toml", None, {EFFECT: 1e-5})
    bad.write_text(bad.read_text().replace(EFFECT, "accel_thermal_lag"))
    with pytest.raises(ConfigError, match=r"known_torque\.accel_thermal_lag: not a torque effect"):
        load_model(body, bad)


def test_known_torque_drift_enters_the_torque_state_only(body):
    # The law's rate from the registry's regressor: zero before the onset, value / 3600 about +Y after.
    fm = load_model(body)
    fm = type(fm)(**{**fm.__dict__, "known_torque": ((EFFECT, 3.6e-3),)})
    x0, P0 = initial_state(fm, body, np.array([0.0, 0.2, 0.0]))
    names = body.accel_names
    tel = Telemetry(Series.empty("MssFrames", names), Series.empty("Housekeeping", names),
                    [Event(int(100e9), "tank_open", "B", value=440.0)])
    t = np.arange(0.0, 200.0, 1.0 / 3.0)
    rate = ModelInputs(fm, body).known_torque_drift(tel, t)
    np.testing.assert_allclose(rate[t < 100.0 - 1e-9], 0.0)
    np.testing.assert_allclose(rate[t > 100.0 + 0.34], [[0.0, 1e-6, 0.0]] * int(np.sum(t > 100.34)), rtol=1e-9)
    # In the process model the drift moves the torque and nothing else directly.
    L = fm.layout
    from test_ekf_models import geometry

    from streamest.ekf import kernel_inputs

    ix, geo, tm = kernel_inputs.index(L), geometry(body), kernel_inputs.terms(L, body)
    a, b = np.empty(L.n), np.empty(L.n)
    inputs = np.zeros(models.INPUTS)
    models.propagate(x0, 0.5, ix, geo, tm, inputs, a)
    models.INPUT.of(inputs[None], "known_torque_drift")[0] = [1e-6, -2e-6, 3e-6]
    models.propagate(x0, 0.5, ix, geo, tm, inputs, b)
    d = b - a
    np.testing.assert_allclose(d[L.slices["torque_N_m"]], [0.5e-6, -1e-6, 1.5e-6], rtol=1e-12)
    d[L.slices["torque_N_m"]] = 0.0
    assert np.all(d == 0.0)
