"""gyro_misalignment and gyro_misalignment_2: a gyro axis tilted toward another tank axis, in the
simulator (the EKF carries them through the plug-in mechanism: tests/test_ekf_models.py checks
their partials).

The expected change is built here from the truth rate, not from the effect modules: axis i tilted
by theta toward tank axis k reads theta * Omega_k more.
"""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest.telemetry.mcap_io import Recording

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
