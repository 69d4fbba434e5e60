"""accel_misalignment_2: a sensitive axis tilted toward s x p, in the simulator and in the EKF.

The expected change is built here from the truth and the geometry, not from the effect module:
a small tilt theta of s toward the unit vector q = s x p (p: s's spin-plane partner, +X for a
Y axis) reads s.f + theta q.f.
"""

from __future__ import annotations

import numpy as np
import pytest

from model_text import ideal_unit_filter

import streamest
from streamest.model import kinematics
from streamest.telemetry.mcap_io import Recording

THETA = 0.01  # rad


def _simulate(path, effects, hours, scenario="steady", seed=5):
    streamest.simulate(scenario, path, hours=hours, seed=seed, effects=effects)
    rec = Recording(path)
    return rec.read(), rec.read_truth()


def test_the_tilt_reads_the_force_along_s_cross_p(tmp_path, body):
    base, _ = _simulate(tmp_path / "a.mcap", [], 300 / 3600)
    tel, truth = _simulate(tmp_path / "b.mcap", [f"accel_misalignment_2:Y1={THETA}"], 300 / 3600)
    j = body.accel_index("Y1")
    d = (tel.frames.accel_counts.astype(float) - base.frames.accel_counts) * body.stack("counts_to_m_s2")
    assert np.all(d[:, [m for m in range(body.n_accel) if m != j]] == 0.0)  # only Y1 is tilted
    s = body.stack("direction")[j]
    p = np.array([1.0, 0.0, 0.0]) - s[0] * s  # Y1's spin-plane partner: +X, made perpendicular
    q = np.cross(s, p / np.linalg.norm(p))
    st, kin = truth["/truth/state"], truth["/truth/kinematics"]
    ik = np.searchsorted(kin.t_ns, st.t_ns)
    f = kinematics.specific_force(body.stack("position_m")[j:j + 1], st.cm_m, kin.rate_rad_s[ik],
                                  kin.rate_dot_rad_s2[ik])[:, 0, :]
    i = np.searchsorted(tel.frames.t_ns, st.t_ns)
    expected = THETA * f @ q
    # 1 %: the 3 Hz low-pass, the factory scale factor (within 0.2 % of 1) and one ADC count.
    assert float(np.sum(d[i, j] * expected) / np.sum(expected ** 2)) == pytest.approx(1.0, abs=0.01)


@pytest.mark.slow
def test_the_ekf_estimates_it_where_the_model_declares_it(tmp_path, body):
    truth_rad = 3e-3
    path = tmp_path / "pass.mcap"
    streamest.simulate("pass", path, hours=3.0, seed=8, effects=[f"accel_misalignment_2:Y1={truth_rad}"],
                       ideal=True)
    # The ideal unit's filter with this one tilt added (the registry's prior, 10x its realistic
    # size): a real unit's default filter carries both tilts of every axis at the unit's 1 mrad.
    r = streamest.replay(path, model=ideal_unit_filter(tmp_path, accel_extra=("accel_misalignment_2",)))
    est = r["final"]["accel_term.accel_misalignment_2"]
    names = list(body.accel_names)
    v, sg = np.array([est[n]["value"] for n in names]), np.array([est[n]["sigma"] for n in names])
    j = names.index("Y1")
    # The filter's own sigma decides: the truth within 3 sigma on Y1, and a sigma small enough
    # that the tilt is seen (a fifth of it); the other sensors' tilts (zero) within 3 sigma too.
    assert abs(v[j] - truth_rad) < 3 * sg[j] and sg[j] < truth_rad / 5, (v[j], sg[j])
    others = [m for m in range(len(names)) if m != j]
    assert np.all(np.abs(v[others]) < 3 * sg[others]), (v, sg)
