"""The diagnosis wing's structure: one dictionary of candidates, evidence paths behind one interface."""

from __future__ import annotations

import inspect

from streamest import effects as fx
from streamest.workflows.diagnosis import dictionary, evidence
from streamest.workflows.diagnosis.paths import PATHS


def test_registry_effects_and_traced_signals_are_entries_of_one_dictionary():
    names = ("Y1", "Z2", "X3", "Z4", "X5", "Y6")
    entries = dictionary.entries(names)
    by_kind = {k: {e.name for e in entries if e.kind == k} for k in ("effect", "signal", "lead")}
    assert by_kind["effect"] == set(fx.REGISTRY)
    traced = {fx.traced.name(t, s.name) for t in fx.traced.TARGETS for s in fx.traced.dictionary(t, names)}
    assert by_kind["signal"] == traced
    assert {"spin_squared", "after_firing", "hpt_squared"} <= by_kind["lead"]
    # an entry names the model-file term it becomes, and a lead none
    assert all(e.term == e.name for e in entries if e.kind != "lead") and all(e.term is None for e in entries
                                                                               if e.kind == "lead")
    # the tracer's interval signals are the entries with an interval regressor (no revolution phase there)
    interval = dictionary.signals("accel", names, interval=True)
    assert interval and not any(s.startswith("phase_") for s in interval)
    assert set(interval) < set(dictionary.signals("accel", names))


def test_every_evidence_path_has_the_one_interface_in_stage_order():
    assert [p.stage for p in PATHS] == sorted((p.stage for p in PATHS), key=evidence.STAGES.index)
    assert len({p.name for p in PATHS}) == len(PATHS)
    for p in PATHS:
        assert p.stage in evidence.STAGES
        for method in ("applies", "gather"):
            assert list(inspect.signature(getattr(p, method)).parameters)[:1] == ["p"], (p.name, method)
    # a pass without batch intervals has the EKF's state path alone
    alone = evidence.PassContext(["x.mcap"], None, None, housekeeping=False)
    assert [p.name for p in PATHS if p.applies(alone)] == ["ekf"]
