"""The one estimator interface (spec/estimator.py) and the registry (streamest/estimators/)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import streamest
from streamest import estimators
from streamest.ekf.replay import replay
from streamest.interval_method.run import batch
from streamest.serialise import json_safe
from streamest.telemetry.mcap_io import Recording

REPLAY_CASE = Path(__file__).resolve().parents[1] / "replay" / "batch_case1" / "recording.mcap"


def test_every_module_is_an_estimator_under_its_own_name():
    assert {"batch", "ekf"} <= set(estimators.names())
    for name in estimators.names():
        spec = estimators.get(name)
        assert spec.name == name and spec.doc and callable(spec.open)
    with pytest.raises(ValueError, match="unknown estimator 'kalman'; known: batch, ekf"):
        estimators.get("kalman")


def test_the_ekf_fed_span_by_span_is_replay(steady_recording):
    ref = replay(steady_recording)
    rec = Recording(steady_recording)
    est = estimators.get("ekf").open(rec.body(), source=rec)
    # fed in uneven pieces, as a link delivers: the same estimate (the stream is cut by the estimator)
    tel = rec.read()
    cuts = np.linspace(tel.frames.t_ns[0], tel.frames.t_ns[-1] + 1, 9).astype(np.int64)
    for a, b in zip(cuts[:-1], cuts[1:]):
        est.feed(tel.between(int(a), int(b)), str(steady_recording))
    est.finish()
    r = est.results()
    np.testing.assert_array_equal(r.state.x, ref.x)
    np.testing.assert_array_equal(r.state.P, ref.P)
    assert r.summary["nis"] == pytest.approx({k: v for k, v in r.summary["nis"].items()})
    tr = r.traces["ekf"]
    assert tr.names == ref.model.layout.names and tr.value.shape == (len(tr.t_s), ref.model.layout.n)


def test_the_batch_through_the_interface_is_batch():
    ref = json_safe({k: v for k, v in batch([REPLAY_CASE]).items() if not k.startswith("_")})
    r = estimators.run("batch", [REPLAY_CASE])
    assert json.dumps(r.summary, sort_keys=True) == json.dumps(ref, sort_keys=True)
    assert [iv.index for iv in r.intervals] == [row["index"] for row in ref["intervals"]]
    # each interval's estimates under the state table's names: here (one spin rate, Eq. 20 not
    # determined) the inertia groups' ratios and torques
    assert any("inertia_ratios.A_over_C" in iv.values for iv in r.intervals)
    for iv in r.intervals:
        group = next(g for g in ref["inertia"]["groups"] if iv.index in g["interval_indices"])
        if "inertia_ratios.A_over_C" in iv.values:
            C = ref["inertia"]["C_fixed_kg_m2"]
            assert iv.values["inertia_ratios.A_over_C"] == (group["principal_moments_kg_m2"][0] / C,
                                                            group["principal_moments_stderr_kg_m2"][0] / C)


def test_a_causal_estimator_takes_one_recording_at_a_time(steady_recording):
    with pytest.raises(ValueError, match="follows one recording at a time"):
        estimators.run("ekf", [steady_recording, steady_recording])
    with pytest.raises(ValueError, match="'batch' is not an estimator that follows the pass"):
        streamest.compare(steady_recording, estimators=("batch",))
