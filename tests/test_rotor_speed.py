"""preprocess/rotor_speed.py: an internal rotor's speed from a channel read a fixed angle of its turn late."""

from __future__ import annotations

import numpy as np

from streamest.preprocess.rotor_speed import rotor_speed_rad_s

LAG_RAD = np.pi / 21  # one commutation at 7 pole pairs (config/tumbling_body.toml)


def _spin_up(t_s: np.ndarray) -> np.ndarray:
    """A flywheel started at 0.05 s: 2000 rad/s^2 up to 210 rad/s, then 20000 rad/s^2 to 1300 rad/s."""
    w = np.clip(2000.0 * (t_s - 0.05), 0.0, 210.0)
    return np.where(t_s > 0.2, np.clip(210.0 + 20000.0 * (t_s - 0.2), 210.0, 1300.0), w)


def _channel(t_s: np.ndarray, first_reading_rad_s: float) -> np.ndarray:
    """What the ESC reports: the speed lag/w earlier, 0 below its first measurable speed."""
    w = _spin_up(t_s)
    for _ in range(20):  # w_read(t) = w(t - lag / w_read(t)), solved by iteration
        w = _spin_up(t_s - LAG_RAD / np.maximum(w, first_reading_rad_s))
    return np.where(w >= first_reading_rad_s, w, 0.0)


def test_the_rotor_speed_is_read_back_from_a_late_channel():
    t = np.arange(0.0, 0.4, 250e-6)
    read = _channel(t, 20.0)
    true = _spin_up(t)
    late = np.abs(read - true)
    back = np.abs(rotor_speed_rad_s(t * 1e9, t * 1e9, read, LAG_RAD, 20.0) - true)
    running = read > 30.0  # from a few ms after the first reading (its jump from 0 interpolates over a sample)
    # Read late, the spin-up (20000 rad/s^2, lag 0.12-0.6 ms there) is off by up to 14 rad/s (rms 3);
    # read back with the lag at the reading at t (not at the reading ahead, as this channel was
    # made), by rms 0.3 and up to 3 rad/s at the profile's corners, where the lag spans a kink.
    rms = lambda e: float(np.sqrt(np.mean(e[running] ** 2)))  # noqa: E731
    assert late[running].max() > 10.0
    assert rms(back) < 0.15 * rms(late) and back[running].max() < 0.25 * late[running].max(), (rms(back), rms(late))
    # Before the first reading (0 while the rotor turns) the speed is the channel's lag / 20 rad/s
    # = 7.5 ms ahead: at least as near as the channel itself, there and just after its jump.
    start = (true > 0) & (read <= 30.0)
    assert start.any() and np.all(back[start] <= late[start] + 1e-9)


def test_no_lag_is_the_channel_interpolated():
    t = np.arange(0.0, 0.1, 1e-3)
    w = _spin_up(t)
    tq = t[:-1] + 5e-4
    assert np.allclose(rotor_speed_rad_s(tq * 1e9, t * 1e9, w, 0.0), np.interp(tq, t, w), rtol=0, atol=1e-9)
    assert np.array_equal(rotor_speed_rad_s(tq * 1e9, t * 1e9, np.zeros_like(t), LAG_RAD, 20.0), np.zeros(len(tq)))


def test_a_lag_without_the_first_reading_is_refused_by_name(tmp_path):
    import pytest

    from streamest.config.body import load_body
    from streamest.config.builtin import builtin_path
    from streamest.config.tables import ConfigError

    text = builtin_path("tumbling_body.toml").read_text()
    assert load_body(builtin_path("tumbling_body.toml")).rotors["flywheel_rad_s"].speed_lag_rad == pytest.approx(LAG_RAD, abs=1e-4)
    bad = tmp_path / "body.toml"
    bad.write_text("\n".join(line for line in text.splitlines() if not line.startswith("first_reading_rad_s")))
    with pytest.raises(ConfigError, match=r"body\.rotor\.flywheel_rad_s\.first_reading_rad_s"):
        load_body(bad)


def test_a_start_s_first_reading_through_a_resampled_channel_s_ringing():
    # The ESC's first reading (20.9 rad/s, held 6 ms), seen through a resampled channel's ringing:
    # 1e-19 and below-zero values before it and a value on the step's edge. The lowest reading
    # would set the lag at 1e-19 rad/s; the start's first reading is the held 20.9.
    from streamest.preprocess.rotor_speed import first_reading_rad_s

    t_ns = np.arange(400) * 250e3
    w = np.where(np.arange(400) < 100, 0.0, 20.9)
    w[200:] = 31.4
    w[:99] = np.random.default_rng(0).choice([1e-19, -3e-3, 2e-2], 99)
    w[99] = 10.6  # the step's edge
    assert first_reading_rad_s(t_ns, w, 20.0) == 20.9
    assert first_reading_rad_s(t_ns, np.zeros(400), 20.0) == 20.0  # no start: the nominal
