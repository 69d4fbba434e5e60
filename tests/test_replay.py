"""Replay regression: the recorded passes in replay/ give their expected results to 1e-9."""

from __future__ import annotations

import json
import shutil

import pytest

from streamest import regression

pytestmark = pytest.mark.boundscheck  # run again with NUMBA_BOUNDSCHECK=1 by .ci/run

CASES = regression.find_cases()


def test_there_is_a_case():
    assert CASES, "replay/ holds no case"


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_replay_case_unchanged(case):
    diffs = regression.check(case)
    assert not diffs, "results changed (if intended: streamest regress --accept):\n" + "\n".join(diffs[:30])


def test_a_change_is_caught(tmp_path):
    case = tmp_path / "case"
    shutil.copytree(CASES[0], case)
    exp = json.loads((case / "expected.json").read_text())
    g = exp["inertia"]["groups"][0]
    g["principal_moments_kg_m2"][0] *= 1 + 1e-8  # beyond the 1e-9 tolerance
    exp["counts"]["intervals"] += 1
    (case / "expected.json").write_text(json.dumps(exp))
    diffs = regression.check(case)
    assert any("principal_moments_kg_m2.0" in d for d in diffs) and any("counts.intervals" in d for d in diffs)
    assert regression.compare({"a": [1.0]}, {"a": [1.0 + 1e-12]}, 1e-9, 0.0) == []


def test_an_estimate_is_compared_within_its_sigma():
    # Round-off of rtol times the estimate's own sigma passes (another CPU); more is a change.
    exp = {"value": [[1e-6, 2.0]], "sigma": [[1e-2, 1e-3]]}
    assert regression.compare({"value": [[1e-6 + 5e-12, 2.0]], "sigma": [[1e-2, 1e-3]]}, exp, 1e-9, 0.0) == []
    diffs = regression.compare({"value": [[1e-6 + 5e-10, 2.0]], "sigma": [[1e-2, 1e-3]]}, exp, 1e-9, 0.0)
    assert diffs == ["value.0.0: expected 1e-06, got 1.0005e-06"]
    assert regression.compare({"value": [[1e-6, 2.0]], "sigma": [[1e-2, 2e-3]]}, exp, 1e-9, 0.0) != []
