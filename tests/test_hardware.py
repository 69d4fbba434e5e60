"""A real unit by default: misaligned axes and gyro scales drawn per hardware seed, recorded in the
truth, seen in the telemetry; the ideal unit on request; and the default EKF carries the angles.

The expected readings are built here from the truth and plain geometry, not from sim/hardware.py.
"""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest.config.body import load_body
from streamest.ekf.output import hardware_truth
from streamest.model import kinematics
from streamest.sim import hardware as hw
from streamest.sim.world import load_world
from streamest.telemetry.mcap_io import Recording


def test_a_unit_is_drawn_per_seed_within_its_ranges(body):
    r = load_world().hardware
    a, b, c = hw.draw(body, r, 3), hw.draw(body, r, 3), hw.draw(body, r, 4)
    assert np.array_equal(a.accel_tilt_rad, b.accel_tilt_rad) and not np.array_equal(a.accel_tilt_rad, c.accel_tilt_rad)
    tilt = np.hypot(*a.accel_tilt_rad.T)
    assert np.all((tilt >= r.accel_misalignment_rad[0]) & (tilt <= r.accel_misalignment_rad[1]))
    off = np.abs(a.gyro_misalignment_rad[~np.eye(3, dtype=bool)])
    assert np.all((off >= r.gyro_misalignment_rad[0]) & (off <= r.gyro_misalignment_rad[1]))
    assert np.all(np.diag(a.gyro_misalignment_rad) == 0.0)
    assert np.all((np.abs(a.gyro_scale_error) >= r.gyro_scale_error[0]) & (np.abs(a.gyro_scale_error) <= r.gyro_scale_error[1]))
    # Each true axis is a unit vector turned by the drawn angle (small-angle: |s' - s| = tilt).
    S = body.stack("direction")
    St = a.sensitive_axes(S)
    assert np.allclose(np.linalg.norm(St, axis=1), 1.0)
    assert np.allclose(np.linalg.norm(St - S, axis=1), tilt, rtol=1e-5)


def test_the_ideal_unit_is_the_drawing(body):
    u = hw.ideal(body, np.array([1e-5, 2e-5, 3e-5]))
    S = body.stack("direction")
    assert np.array_equal(u.sensitive_axes(S), S / np.linalg.norm(S, axis=1, keepdims=True))
    assert np.array_equal(u.gyro_axes(body.gyro.axes), body.gyro.axes)


def test_hardware_table_is_validated(tmp_path):
    text = load_world().source
    bad = tmp_path / "w.toml"
    src = open(text).read().replace('body = "sloshsat.toml"', f'body = "{load_body().source}"')
    bad.write_text(src.replace("accel_misalignment_rad = [0.5e-3, 1.5e-3]", "accel_misalignment_rad = [2e-3, 1e-3]"))
    with pytest.raises(ValueError, match=r"hardware.*accel_misalignment_rad.*low <= high"):
        load_world(bad)


@pytest.fixture(scope="module")
def real_and_ideal(tmp_path_factory):
    d = tmp_path_factory.mktemp("hw")
    a, b = d / "real.mcap", d / "ideal.mcap"
    streamest.simulate("steady", a, hours=120 / 3600, seed=5, hardware_seed=9)
    streamest.simulate("steady", b, hours=120 / 3600, seed=5, ideal=True)
    return Recording(a), Recording(b)


def test_the_telemetry_reads_along_the_recorded_axes(real_and_ideal, body):
    real, ideal = real_and_ideal
    md = real.metadata("streamest.simulation")
    assert md["hardware"]["ideal"] is False and md["hardware"]["seed"] == 9
    assert ideal.metadata("streamest.simulation")["hardware"]["ideal"] is True
    ref = hardware_truth(md, body.accel_names, body.gyro.names)
    truth = real.read_truth()
    st, kin = truth["/truth/state"], truth["/truth/kinematics"]
    ik = np.searchsorted(kin.t_ns, st.t_ns)
    f = kinematics.specific_force(body.stack("position_m"), st.cm_m, kin.rate_rad_s[ik], kin.rate_dot_rad_s2[ik])
    S = body.stack("direction")
    # The tilt directions, written out: X axes toward +Z, Y and Z axes toward +X, then s x p.
    P = np.array([[0.0, 0.0, 1.0] if np.argmax(np.abs(s)) == 0 else [1.0, 0.0, 0.0] for s in S])
    P = P - np.einsum("mk,mk->m", P, S)[:, None] * S
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    th1, th2 = ref["accel_term.accel_misalignment"], ref["accel_term.accel_misalignment_2"]
    axes = S + th1[:, None] * P + th2[:, None] * np.cross(S, P)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    expected = np.einsum("nmk,mk->nm", f, axes)
    tilt_part = expected - np.einsum("nmk,mk->nm", f, S)
    # The truth's reading holds the c.m.'s motion too (slosh terms, 1e-9 m/s^2 here); the tilt's part is 1e-6-1e-5.
    miss = np.sqrt(((st.accel_nominal_m_s2 - expected) ** 2).mean(0))
    assert np.all(miss < 0.01 * np.sqrt((tilt_part ** 2).mean(0))), (miss, tilt_part.std(0))
    # The gyros: each reads (1 + k) times the rate along its own tilted axis (noise 1e-5 rad/s a sample).
    tel = real.read()
    i = np.searchsorted(tel.frames.t_ns, kin.t_ns)
    G = np.eye(3) + np.array(md["hardware"]["gyro_misalignment_rad"])
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    k = np.array(list(md["hardware"]["gyro_scale_error"].values()))
    model = (kin.rate_rad_s @ G.T) * (1 + k) + np.array(md["gyro_bias_rad_s"])
    e = tel.frames.gyro_rad_s[i] - model
    n = len(e)
    # The mean error is the noise's mean (sigma / sqrt(n)) and float32 rounding: 5 sigma of it.
    assert np.all(np.abs(e.mean(0)) < 5 * body.gyro.noise_rad_s / np.sqrt(n) + 1e-7)
