"""Configuration: the built-in files load, and bad files give errors naming file, key and problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from model_text import filter_text

from streamest.config.body import load_body
from streamest.config.builtin import builtin_path, scenario_names
from streamest.config.tables import ConfigError
from streamest.sim.scenario import load_scenario
from streamest.sim.world import load_world

SLOSHSAT = builtin_path("sloshsat.toml").read_text()


def test_builtin_body(body):
    assert body.accel_names == ("Y1", "Z2", "X3", "Z4", "X5", "Y6")
    assert body.mass_kg == 129.0
    assert body.sample_rate_hz == 30.0 and body.housekeeping_rate_hz == 3.0
    assert body.geometry_assumed
    np.testing.assert_allclose(np.linalg.norm(body.stack("direction"), axis=1), 1.0)
    # Seismic points within the paper's box [617, 505, 625] mm from O_M.
    box = body.stack("position_m") - np.array([-0.2985, -0.2525, -0.4525])
    assert np.all(box >= -1e-9) and np.all(box <= np.array([0.617, 0.505, 0.625]) + 1e-9)
    # The paper's case-1 J_mean is the default inertia.
    np.testing.assert_allclose(body.inertia_kg_m2[1, 1], 14.499)


@pytest.mark.parametrize("name", scenario_names())
def test_builtin_scenarios_load(name, world):
    sc = load_scenario(name)
    assert sc.passes and sc.telemetry_s > 0


def test_scenarios_match_the_paper():
    c1, c2 = load_scenario("case1"), load_scenario("case2")
    assert c1.passes[0].spin_rad_s == pytest.approx(-0.16, abs=0.005) and c1.hpt_initial_bar == 83
    assert c2.passes[0].spin_rad_s == pytest.approx(0.128, abs=0.001) and c2.hpt_initial_bar == 0
    mission = load_scenario("mission")
    assert len(mission.passes) == 10
    assert mission.telemetry_s / 3600 == pytest.approx(26, abs=1.0)


def write(tmp_path: Path, text: str, name: str = "body.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def replace_once(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


@pytest.mark.parametrize("edit, expected", [
    (("mass_kg = 129.0", ""), ["body.toml", "mass_kg", "missing"]),
    (("position_m = [-0.2765, -0.2345, 0.1455]", "position_m = [-0.2765, -0.2345]"),
     ["body.toml", "position_m", "3"]),
    (("direction = [0.0, 1.0, 0.0]", "direction = [0.0, 0.9, 0.0]"),
     ["body.toml", "direction", "unit"]),
    (("mass_kg = 129.0", "mass_kg = \"heavy\""), ["body.toml", "mass_kg", "number"]),
    (("lowpass_order = 2", "lowpass_order = 2\nlowpas_hz = 3.0"), ["body.toml", "lowpas_hz", "unknown"]),
])
def test_body_errors_name_file_key_and_problem(tmp_path, edit, expected):
    path = write(tmp_path, replace_once(SLOSHSAT, *edit))
    with pytest.raises(ConfigError) as exc:
        load_body(path)
    msg = str(exc.value)
    for word in expected:
        assert word.lower() in msg.lower(), msg


def test_unknown_accelerometer_in_sim_truth(tmp_path, body):
    text = builtin_path("sloshsat_sim.toml").read_text()
    bad = replace_once(text, "[accelerometers.Y1]", "[accelerometers.Q7]")
    path = write(tmp_path, bad, "sim.toml")
    with pytest.raises(ConfigError) as exc:
        load_world(path, body)
    assert "Q7" in str(exc.value) and "sim.toml" in str(exc.value)


def test_unknown_scenario_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="unknown scenario 'nope'.*steady"):
        load_scenario("nope")
    path = write(tmp_path, "name = \n", "broken.toml")
    with pytest.raises(ConfigError, match="broken.toml"):
        load_scenario(path)


def test_scenario_errors(tmp_path):
    text = builtin_path("scenarios/pass.toml").read_text()
    bad = replace_once(text, 'pair = "Z1-Z4"', 'pair = "Z9-Z9"')
    path = write(tmp_path, bad, "pass.toml")
    import streamest

    with pytest.raises(ConfigError, match="Z9-Z9"):
        streamest.simulate(path, tmp_path / "x.mcap", hours=0.01)
    assert not (tmp_path / "x.mcap").exists()  # nothing half-written
    bad = replace_once(text, "duration_h = 6.0", "duration_h = -6.0")
    with pytest.raises(ConfigError, match="duration_h"):
        load_scenario(write(tmp_path, bad, "neg.toml"))


@pytest.mark.parametrize("state_line, match", [
    ('torque_terms = ["torque_rate_damping"]', "either known or estimated"),
    ("", "declare it in \\[state\\] torque_terms"),
])
def test_a_torque_effect_is_known_or_estimated_once(tmp_path, body, state_line, match):
    from streamest.spec.model_file import load_model

    text = filter_text(extra_state=state_line)
    p = tmp_path / "m.toml"
    p.write_text(text + "\n[known_torque]\ntorque_rate_damping = 1e-6\n")
    with pytest.raises(ConfigError, match=match):
        load_model(body, p)
