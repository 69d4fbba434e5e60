"""gyro_misalignment and gyro_misalignment_2: a gyro axis tilted toward another tank axis, in the
simulator and in the EKF (which carries both by default, config/filter.toml gyro_terms).

The expected change is built here from the truth rate, not from the effect modules: axis i tilted
by theta toward tank axis k reads theta * Omega_k more.
"""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest.telemetry.mcap_io import Recording

from model_text import ideal_unit_filter

THETA = 2e-3  # rad


def _simulate(path, effects, hours=120 / 3600, scenario="steady", seed=5):
    streamest.simulate(scenario, path, hours=hours, seed=seed, effects=effects, ideal=True)
    rec = Recording(path)
    return rec.read(), rec.read_truth()


@pytest.mark.parametrize("name, axis, toward", [("gyro_misalignment", "GZ", 0), ("gyro_misalignment_2", "GX", 2)])
def test_the_tilt_reads_the_rate_about_the_other_axis(tmp_path, name, axis, toward):
    base, _ = _simulate(tmp_path / "a.mcap", [])
    tel, truth = _simulate(tmp_path / "b.mcap", [f"{name}:{axis}={THETA}"])
    i = ["GX", "GY", "GZ"].index(axis)
    d = tel.frames.gyro_rad_s.astype(float) - base.frames.gyro_rad_s
    assert np.all(d[:, [k for k in range(3) if k != i]] == 0.0)  # only that axis
    kin = truth["/truth/kinematics"]
    expected = THETA * kin.rate_rad_s[:, toward]
    # float32 telemetry: 3e-8 rad/s rounding on a 2e-5..4e-4 rad/s change.
    assert np.allclose(d[:, i], expected, atol=1e-7)


@pytest.mark.slow
def test_the_default_ekf_carries_the_tilt_and_stays_consistent(tmp_path):
    """A tilt of GX toward the spin axis (2 sigma of the unit's 2e-4 specification) on a 3 h pass:
    without the term the gyros' frame looks turned and the inertia axes come out 5 sigma off
    (measured); the default filter, which carries the triad's tilts, stays within 3 sigma."""
    truth_rad = 4e-4
    path = tmp_path / "pass.mcap"
    streamest.simulate("pass", path, hours=3.0, seed=8, effects=[f"gyro_misalignment:GX={truth_rad}"], ideal=True)
    with_terms = streamest.replay(path)["truth_check"]
    without = streamest.replay(path, model=ideal_unit_filter(tmp_path))["truth_check"]
    assert abs(without["inertia_axes_rad"]["z"][0]) > 3, without["inertia_axes_rad"]
    for block in ("inertia_axes_rad", "gyro_bias_rad_s", "rate_rad_s", "gyro_term.gyro_misalignment",
                  "gyro_term.gyro_misalignment_2"):
        assert np.all(np.abs(with_terms[block]["z"]) < 3), (block, with_terms[block])
