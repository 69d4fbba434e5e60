"""The tracer's overlapping Allan deviation against an independent implementation (allantools' oadev)."""

import numpy as np
import pytest

from streamest.workflows.diagnosis.allan import overlapping_adev

allantools = pytest.importorskip("allantools")


@pytest.mark.parametrize("kind", ["white", "walk"])
def test_overlapping_adev_equals_allantools(kind):
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 1e-3, 20_000)
    if kind == "walk":
        x = np.cumsum(x) * 1e-2
    x[:3] = np.nan  # a leading gap, trimmed by both
    dt = 1.0 / 3.0
    taus = np.logspace(np.log10(1.0), np.log10(600.0), 15)
    ours = overlapping_adev(x, dt, taus)
    tau, adev, _err, n = allantools.oadev(x, rate=1.0 / dt, data_type="freq", taus=taus)
    np.testing.assert_allclose(ours.tau_s, tau, rtol=1e-12)
    np.testing.assert_array_equal(ours.n, n)
    np.testing.assert_allclose(ours.adev, adev, rtol=1e-9)


def test_white_noise_slope_is_minus_one_half():
    x = np.random.default_rng(3).normal(0.0, 1.0, 200_000)
    a = overlapping_adev(x, 1.0, np.logspace(0, 3, 10))
    slope = np.polyfit(np.log(a.tau_s), np.log(a.adev), 1)[0]
    assert abs(slope + 0.5) < 0.05  # 10 taus of 2e5 samples: the slope's scatter is ~0.02


def test_too_short_gives_no_taus():
    a = overlapping_adev(np.ones(3), 1.0, np.array([5.0, 10.0]))
    assert a.tau_s.size == 0 and a.adev.size == 0
