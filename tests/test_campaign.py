"""Campaigns: the spec and its keys, the local and Dask engines (its own cluster or one joined by
address) giving the same aggregate, a killed campaign resumed without recomputing, and a failed
task reported without stopping the rest."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import streamest
from streamest.workflows.campaigns import spec as spec_mod
from streamest.config.tables import ConfigError

ROOT = Path(__file__).resolve().parents[1]

TINY = """[campaign]
name = "tiny"
run = "replay"
scenarios = ["steady"]
hours = 0.25
seeds = {seeds}
"""


def _spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_spec_expands_the_grid_with_stable_keys(tmp_path):
    model = tmp_path / "wide.toml"
    model.write_text((ROOT / "config" / "filter.toml").read_text())
    text = """[campaign]
run = "diagnose"
scenarios = ["pass"]
seeds = [3, 5]
[cases]
clean = []
tilt = ["accel_misalignment:Y1=2e-3"]
[settings]
default = {}
wide = { model = "wide.toml" }
"""
    c = spec_mod.load(_spec(tmp_path, text))
    assert len(c.tasks) == 2 * 2 * 2
    assert {t.seed for t in c.tasks} == {3, 5}
    keys = [t.key for t in c.tasks]
    assert len(set(keys)) == 8 and keys == [t.key for t in spec_mod.load(tmp_path / "spec.toml").tasks]
    # Editing a file a task names re-keys exactly the tasks that use it.
    model.write_text(model.read_text() + "\n# edited\n")
    again = spec_mod.load(tmp_path / "spec.toml").tasks
    changed = {t.setting for t, k in zip(again, keys) if t.key != k}
    assert changed == {"wide"}


@pytest.mark.parametrize("text, match", [
    ('[campaign]\nrun = "fly"\nscenarios = ["steady"]\n', "campaign.run"),
    ('[campaign]\nrun = "replay"\nscenarios = ["nowhere"]\n', "campaign.scenarios.*nowhere"),
    ('[campaign]\nrun = "replay"\nscenarios = ["steady"]\n[cases]\nx = ["no_such_effect"]\n', "cases.x.*no_such_effect"),
    ('[campaign]\nrun = "replay"\nscenarios = ["steady"]\n[settings]\nw = { model = "gone.toml" }\n',
     "settings.w.model.*gone.toml"),
    ('[campaign]\nrun = "replay"\nscenarios = ["steady"]\nseeds = [1, 1]\n', "same task twice"),
    ('[campaign]\nrun = "replay"\nscenarios = ["steady"]\nseed = 3\n', "seed"),
])
def test_bad_spec_names_file_and_key(tmp_path, text, match):
    p = _spec(tmp_path, text)
    with pytest.raises(ConfigError, match=match) as e:
        spec_mod.load(p)
    assert str(p) in str(e.value)


@pytest.mark.slow
def test_local_dask_and_a_joined_cluster_give_the_same_aggregate(tmp_path):
    spec = _spec(tmp_path, TINY.format(seeds=2))
    a = streamest.campaign(spec, tmp_path / "local", engine="local", workers=2)
    b = streamest.campaign(spec, tmp_path / "dask", engine="dask", workers=2)
    assert a["tasks"]["computed"] == b["tasks"]["computed"] == 2
    assert a["aggregate"]["groups"] == b["aggregate"]["groups"]
    g = a["aggregate"]["groups"]["steady clean"]
    assert g["tasks"] == 2 and 0.0 <= g["nees"]["pass_rate"] <= 1.0 and len(g["nees"]["values"]) == 2
    assert g["errors"]["rate_rad_s[x]"]["z_std"] > 0  # two seeds, two different noise draws
    assert (tmp_path / "local" / "report.md").read_text().count("NEES") >= 1
    assert all(Path(f).is_file() for f in a["outputs"]["figures"])
    # Joining a running cluster by its address (as --address does): the same aggregate again.
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        c = streamest.campaign(spec, tmp_path / "joined", engine="dask", address=cluster.scheduler_address)
    assert c["tasks"]["computed"] == 2 and c["aggregate"]["groups"] == a["aggregate"]["groups"]


@pytest.mark.slow
def test_killed_campaign_resumes_without_recomputing(tmp_path):
    spec = _spec(tmp_path, TINY.format(seeds=4))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "streamest.cli", "campaign", str(spec), "-o", str(out),
                             "--workers", "1"], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # Off a terminal the progress is a line per finished task: kill right after the first one.
    for line in proc.stderr:
        if " 1 done," in line:
            break
    os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its worker, mid-run
    proc.wait()
    results = out / "results"
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in results.glob("*.json")}
    assert 1 <= len(before) < 4, "the kill came too late to test a resume"
    r = streamest.campaign(spec, out, workers=1)
    assert r["tasks"]["reused"] == len(before) and r["tasks"]["computed"] == 4 - len(before)
    for name, (data, mtime) in before.items():  # nothing already done was run or written again
        assert (results / name).read_bytes() == data and (results / name).stat().st_mtime_ns == mtime
    assert streamest.campaign(spec, out, workers=1)["tasks"]["computed"] == 0
    assert not list(results.glob("*.part"))


@pytest.mark.slow
def test_failed_task_is_reported_and_the_rest_finish(tmp_path):
    good = tmp_path / "good.mcap"
    streamest.simulate("steady", good, hours=0.1, seed=4)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    spec = _spec(tmp_path, '[campaign]\nrun = "replay"\nrecordings = ["good.mcap", "bad.mcap", "missing.mcap"]\n')
    r = streamest.campaign(spec, tmp_path / "out", workers=2)
    assert r["tasks"]["total"] == 3 and r["tasks"]["failed"] == 2
    errors = {Path(f["label"]).name: f["error"] for f in r["aggregate"]["failed"]}
    assert set(errors) == {"bad.mcap", "missing.mcap"}
    assert "bad.mcap" in errors["bad.mcap"] and "missing.mcap" in errors["missing.mcap"]
    assert r["aggregate"]["groups"]["default"]["tasks"] == 1  # the good recording's result stands
    assert "Failed tasks" in (tmp_path / "out" / "report.md").read_text()
    # The CLI exits non-zero with the failures named.
    cli = subprocess.run([sys.executable, "-m", "streamest.cli", "campaign", str(spec), "-o", str(tmp_path / "out"),
                          "--quiet"], cwd=ROOT, capture_output=True, text=True)
    assert cli.returncode == 1 and "missing.mcap" in cli.stdout
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["tasks"]["computed"] == 2  # failures retried


def test_a_compare_campaign_scores_the_batch_against_the_truth(tmp_path):
    """run = "compare" (issue 21): per task compare's consistency per parameter group and the batch's
    z against the truth; the aggregate pools them; ideal = true simulates the ideal unit."""
    spec = tmp_path / "c.toml"
    spec.write_text('[campaign]\nrun = "compare"\nscenarios = ["pass"]\nhours = 1.5\nseeds = [1]\nideal = true\n')
    r = streamest.campaign(spec, tmp_path / "out", workers=1)
    assert r["tasks"]["failed"] == 0, r["aggregate"]["failed"]
    (task,) = spec_mod.load(spec).tasks
    assert task.ideal
    res = json.loads((tmp_path / "out" / "results" / f"{task.key}.json").read_text())
    assert "inertia" in res["by_parameter"]
    z = [e for e in res["batch_truth_z"] if e["parameter"].startswith("inertia_ratios.")]
    assert z and all(abs(e["z"]) < 10 for e in z)  # one value per group and parameter, finite
    g = r["aggregate"]["groups"]["pass clean"]
    assert g["batch_inertia_ratios_within_3sigma"]["count"] == len(z)
    assert 0 < g["fraction_within_3sigma"][0] <= 1
    assert "compare's fraction" in (tmp_path / "out" / "report.md").read_text()
