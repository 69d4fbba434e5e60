"""The telemetry context (preprocess/context.py): one list of signals, supplied in one place, read by name."""

from __future__ import annotations

import numpy as np
import pytest

from streamest import effects as fx
from streamest.preprocess import context, hk_dynamics, housekeeping
from streamest.telemetry.frames import Series


def test_every_telemetry_signal_has_a_stage_and_every_stage_signal_is_known():
    supplied = set().union(*context.STAGES.values())
    assert set(fx.TELEMETRY_SIGNALS) <= supplied, set(fx.TELEMETRY_SIGNALS) - supplied
    assert supplied <= set(fx.TELEMETRY_SIGNALS) | set(fx.STATE_SIGNALS), supplied - set(fx.TELEMETRY_SIGNALS)


def _housekeeping(body, n: int) -> Series:
    names = body.accel_names
    rng = np.random.default_rng(3)
    return Series("Housekeeping", {"t_ns": np.arange(n, dtype=np.int64) * 333_333_333,
                                   "accel_temperature_degC": 20.0 + rng.normal(size=(n, len(names))).astype(np.float32),
                                   "box_temperature_degC": np.full(n, 21.5, np.float32),
                                   "hpt_bar": np.linspace(300.0, 290.0, n).astype(np.float32),
                                   "bus_voltage_V": np.full(n, 28.0, np.float32)}, names)


def test_the_updates_stage_supplies_its_signals_from_housekeeping_rows(body):
    n, m = 40, body.n_accel
    hk = _housekeeping(body, n)
    rows = housekeeping.rows(hk, np.full(n, 0.25), np.full((n, m), 1e-3), hk_dynamics.HkDynamics())
    t = hk.t_s
    ctx = context.from_rows(rows, body, lambda: np.zeros(n), time_since_leak_s=t - 5.0, t_s=t,
                            gyro_rad_s=np.tile([0.0, 0.2, 0.0], (n, 1)))
    for name in context.STAGES["updates"]:
        v = getattr(ctx, name)
        assert v is not None, name
    # each channel where the table says, read back by name
    np.testing.assert_array_equal(ctx.hpt_bar[:, 0], hk.hpt_bar.astype(float))
    np.testing.assert_array_equal(ctx.accel_temperature_degC, hk.accel_temperature_degC.astype(float))
    np.testing.assert_array_equal(ctx.accel_temperature_rate_degC_s, np.full((n, m), 1e-3))
    assert set(ctx.housekeeping_dynamics) == {name for name, _w in hk_dynamics.columns(m)}
    # the dip shift's regressor is minus the deficit (the reading drops by k per volt)
    X = context.linear_regressors(("bus_voltage_dip", "hpt"), rows, body)
    np.testing.assert_array_equal(X[:, :, 0], np.full((n, m), -0.25))
    np.testing.assert_array_equal(X[:, :, 1], np.repeat(hk.hpt_bar.astype(float)[:, None], m, 1))


def test_a_stage_without_a_signal_names_it(body):
    n = 5
    rows = np.zeros((n, housekeeping.width(body.n_accel, dynamics=False)))
    ctx = context.from_rows(rows, body)
    with pytest.raises(fx.SignalError, match="sun_azimuth_rad"):
        fx.get("accel_sun_heating").regressor(ctx)
    with pytest.raises(fx.SignalError, match="no dynamics"):
        ctx.housekeeping_dynamics
    with pytest.raises(ValueError, match="unknown signal"):
        context.build(body, sun_azimuth=np.zeros(3))
