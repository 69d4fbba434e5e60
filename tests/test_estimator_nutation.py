"""The nutation estimator (streamest/estimators/nutation.py): A/C and B/C from the gyros alone, window by window."""

from __future__ import annotations

import numpy as np
import pytest

import streamest
from streamest import estimators
from streamest.model.inertia import principal_axes
from streamest.telemetry.mcap_io import Recording


@pytest.fixture(scope="module")
def steady_half_hour(tmp_path_factory):
    """Half an hour of the steady scenario (0.2 rad/s, seed 13): a real unit, its gyro axes tilted."""
    path = tmp_path_factory.mktemp("nut") / "steady.mcap"
    streamest.simulate("steady", path, hours=0.5, seed=13)
    return path


def test_each_window_finds_the_true_ratios_within_its_sigma(steady_half_hour):
    r = estimators.run("nutation", [steady_half_hour])
    rec = Recording(steady_half_hour)
    md = rec.metadata("streamest.simulation")
    true = principal_axes(np.array(md["inertia_kg_m2"])).moments_kg_m2[:2] / rec.body().preflight_major_moment_kg_m2
    tr = r.traces["nutation"]
    # at 0.2 rad/s three nutation periods take about 100 s: the half hour holds several windows
    assert len(tr.t_s) >= 5 and r.summary["identified"] == len(tr.t_s)
    z = (tr.value - true) / tr.sigma
    # each window's formal sigma comes from its own fit's noise: |z| within 3.5 on every window
    # (10 windows x 2 ratios, normal z: a false alarm 1 time in 100)
    assert np.all(np.abs(z) < 3.5), z
    # and they scatter as their sigmas say (chi2 per dof of order 1, not 0.1 nor 10)
    assert 0.2 < np.mean(z ** 2) < 3.0, np.mean(z ** 2)
    f = r.summary["final"]["inertia_ratios.A_over_C"]
    assert abs(f["value"] - true[0]) < 3.5 * f["sigma"] and f["sigma"] < 2e-3


def test_the_windows_do_not_depend_on_how_the_stream_is_cut(steady_half_hour):
    ref = estimators.run("nutation", [steady_half_hour]).traces["nutation"]
    rec = Recording(steady_half_hour)
    est = estimators.get("nutation").open(rec.body())
    tel = rec.read()
    cuts = np.linspace(tel.frames.t_ns[0], tel.frames.t_ns[-1] + 1, 23).astype(np.int64)
    for a, b in zip(cuts[:-1], cuts[1:]):
        est.feed(tel.between(int(a), int(b)))
    est.finish()
    tr = est.results().traces["nutation"]
    np.testing.assert_array_equal(tr.value, ref.value)
    np.testing.assert_array_equal(tr.t_s, ref.t_s)


def test_compare_takes_it_by_name(steady_half_hour):
    r = streamest.compare(steady_half_hour, estimators=("nutation",))
    assert r["estimates"] == ["nutation"]
    c = r["consistency"]
    assert c["pairs"] > 0 and set(c["by_parameter"]) == {"inertia"}
    e = next(iv["params"]["inertia_ratios.A_over_C"] for iv in r["intervals"] if iv["params"])
    assert set(e) >= {"batch", "nutation", "z_nutation_batch"}
