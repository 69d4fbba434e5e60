"""torque_rate_damping: a torque -c Omega acting on the dynamics, in the simulator and in the EKF.

The simulator's spin must decay as exp(-c t / C) (C the major moment) relative to the same run
without it, from the physics, not from the effect module; the EKF, with the torque term in its
state and the torque's random walk off (else the walk absorbs a torque that changes only with
the spin plateaus), must recover c within its sigma, and find nothing on a pass without it.
"""

from __future__ import annotations

import numpy as np
import pytest

from model_text import filter_text

import streamest
from streamest.model.inertia import principal_axes
from streamest.telemetry.mcap_io import Recording

C_TRUE = 2.0e-5  # N m s/rad: 10x the realistic magnitude, so that 3 h resolve it (sigma ~1e-6)


def test_the_spin_decays_at_c_over_the_major_moment(tmp_path, world):
    c = 1e-3
    spins = []
    for k, effects in enumerate(([], [f"torque_rate_damping={c}"])):
        p = tmp_path / f"{k}.mcap"
        streamest.simulate("steady", p, hours=600 / 3600, seed=2, effects=effects)
        spins.append(Recording(p).read_truth()["/truth/state"])
    t = spins[0].t_s
    slope = np.polyfit(t, np.log(spins[1].spin_rad_s / spins[0].spin_rad_s), 1)[0]
    C = principal_axes(world.inertia_kg_m2).moments_kg_m2[2]
    # 0.1 %: the transverse rates (nutation, 1 % of the spin) and the slosh rotor's share.
    assert slope == pytest.approx(-c / C, rel=1e-3)
    tau = Recording(tmp_path / "1.mcap").read_truth()
    kin, st = tau["/truth/kinematics"], spins[1]
    w = kin.rate_rad_s[np.searchsorted(kin.t_ns, st.t_ns)]
    np.testing.assert_allclose(st.torque_N_m - spins[0].torque_N_m, -c * w, rtol=1e-9, atol=1e-15)


def _model(tmp_path):
    text = filter_text(extra_state='torque_terms = ["torque_rate_damping"]')
    walk = "rad/s^2 / sqrt(Hz)\ntorque_N_m = 1.0e-6"
    assert walk in text
    p = tmp_path / "m.toml"
    p.write_text(text.replace(walk, "rad/s^2 / sqrt(Hz)\ntorque_N_m = 0.0"))
    return p


@pytest.mark.slow
@pytest.mark.parametrize("c_true", [C_TRUE, 0.0])
def test_the_ekf_estimates_it_where_the_model_declares_it(tmp_path, c_true):
    path = tmp_path / "pass.mcap"
    streamest.simulate("pass", path, hours=3.0, seed=8, effects=[f"torque_rate_damping={c_true}"] if c_true else [])
    r = streamest.replay(path, model=_model(tmp_path))
    est = r["final"]["torque_term.torque_rate_damping"]
    v, s = est["value"][0], est["sigma"][0]
    assert abs(v - c_true) < 3 * s and s < C_TRUE / 5, (v, s)
    # The external torque (state plus the term) against the truth's, within 3 sigma.
    assert r["truth_check"]["torque_N_m"]["with_terms"] == ["torque_rate_damping"]
    assert max(abs(z) for z in r["truth_check"]["torque_N_m"]["z"]) < 3
