"""The state block cm_spin_shift_m_per_rad2_s2: the liquid's shift of the c.m. with the spin in the EKF's state.

d_C = cm_m + shift |Omega|^2 (model.kinematics.cm_of_spin, Fig. 7's law, as the batch fit's c.m. curve
and the simulator's quasi-static c.m. have it). A model file declares the block; nothing but its
physics (ekf/models.py, its partials generated from the law) knows it by name.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import streamest
from streamest.config.builtin import builtin_path
from streamest.ekf.replay import replay
from streamest.ekf.output import summary
from streamest.spec.model_file import load_layout
from streamest.telemetry.mcap_io import Recording

from test_ekf_models import _check_rows, _predict, setup

BLOCK = "cm_spin_shift_m_per_rad2_s2"
PLATEAUS = """name = "plateaus"
description = "Two spin plateaus, 0.25 and 0.5 rad/s, a spin-up between."
seed = 1
hpt_bar = 0.0

[[pass]]
start_s = 0.0
duration_h = 0.9
spin_rad_s = 0.25
nutation_rad_s = 2.0e-3

[[pass.manoeuvre]]
t_s = 1500.0
spin_to_rad_s = 0.5
"""


def model_with_shift(folder):
    """The built-in filter with the block, its prior 0.1 m/(rad/s)^2, and the c.m. no longer loosened
    at a manoeuvre nor walking fast (the law now carries what the walk followed)."""
    text = builtin_path("filter.toml").read_text()
    text = re.sub(r"(?m)^blocks = \[", f'blocks = ["{BLOCK}", ', text, count=1)
    text = text.replace("[initial_sigma]", f"[initial_sigma]\n{BLOCK} = 0.1", 1)
    section, out = "", []
    for line in text.split("\n"):
        section = line.split("]")[0] + "]" if line.startswith("[") else section
        if line.startswith("cm_m =") and section == "[manoeuvre]":
            line = "cm_m = 0.0"
        elif line.startswith("cm_m =") and section == "[process_noise_density]":
            line = "cm_m = 1.0e-7"
        out.append(line)
    path = folder / "with_shift.toml"
    path.write_text("\n".join(out))
    return path


def test_the_table_entry_gives_the_layout_names_and_index(body, tmp_path):
    L = load_layout(body, model_with_shift(tmp_path))
    assert L.names[L.slices[BLOCK]] == tuple(f"{BLOCK}[{c}]" for c in "xyz")
    _, _, ix, _, _ = setup(body, L)
    assert ix.cmspin == L.index(BLOCK) >= 0


def test_the_accelerometers_jacobian_through_the_shift(body, tmp_path):
    L = load_layout(body, model_with_shift(tmp_path))
    L, x, ix, geo, tm = setup(body, L)
    x[L.slices[BLOCK]] = [-0.012, 0.004, -0.04]
    rng = np.random.default_rng(4)
    x_lin = rng.normal(0, 1.0, (body.n_accel, len(L.accel_terms)))
    _check_rows(_predict(L, ix, geo, tm, x_lin), x, body.n_accel)


@pytest.fixture(scope="module")
def plateaus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shift")
    (folder / "plateaus.toml").write_text(PLATEAUS)
    streamest.simulate(folder / "plateaus.toml", folder / "plateaus.mcap", seed=4)
    return folder / "plateaus.mcap", model_with_shift(folder)


def test_the_ekf_learns_the_shift_across_two_plateaus(plateaus):
    path, model = plateaus
    s = summary(replay(path, model), Recording(path))
    tc = s["truth_check"]
    # the truth: the world's law (the simulator's c.m. follows |Omega|^2 through a 60 s lag, settled
    # on the plateaus); along the spin (y) the c.m. is not observable, so its shift neither
    z = np.array(tc[BLOCK]["z"])
    assert np.all(np.abs(z) < 3.0), tc[BLOCK]
    sig = np.array(tc[BLOCK]["sigma"])
    assert sig[0] < 0.02 and sig[2] < 0.02, sig  # well inside the 0.1 prior in the spin plane
    assert np.all(np.abs(np.array(tc["cm_m"]["z"])) < 3.0), tc["cm_m"]
