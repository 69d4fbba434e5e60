"""Outputs under concurrency and signals, the live path's ends, inputs checked against each other,
and bounds (issue 39): each case ends in one clear line, and a good file is never lost."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from streamest.cli import main
from streamest.live.loopback import free_udp_port
from streamest.outputs import OutputError, check_space, claim, lock_path, partial_path, release
from streamest.telemetry.mavlink.link import Link
from streamest.telemetry.mcap_io import Recording

SHARED = Path(__file__).resolve().parents[2] / "shared" / "measured" / "tumbling-body"


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "streamest.cli", *args]


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


class _Holder:
    """Another process holding the claim on an output, as a writer in progress does."""

    def __init__(self, path: Path) -> None:
        code = ("import sys; from streamest.outputs import claim; claim(sys.argv[1]); print('held', flush=True); "
                "sys.stdin.readline()")
        self.p = subprocess.Popen([sys.executable, "-c", code, str(path)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True)
        assert self.p.stdout.readline().strip() == "held"

    def __enter__(self) -> "_Holder":
        return self

    def __exit__(self, *_exc) -> None:
        self.p.communicate("\n", timeout=30)


def test_partial_names_are_the_processes_own():
    p = partial_path("out/est.mcap")
    assert p.parent == Path("out") and p.suffix == ".mcap" and f"partial-{os.getpid()}" in p.name


def test_a_second_writer_is_refused_in_one_line_and_the_good_file_is_kept(steady_recording, tmp_path, capsys):
    out = tmp_path / "same.mcap"
    out.write_bytes(b"a good recording")
    before = _sha(out)
    with _Holder(out) as h:
        for args in (["simulate", "--hours", "0.01", "-o", str(out), "--force", "--quiet"],
                     ["replay", str(steady_recording), "-o", str(out), "--force", "--quiet"]):
            assert main(args) == 2
            line = _one_line(capsys.readouterr().err)
            assert "another process" in line and f"pid {h.p.pid}" in line and str(out) in line
    assert _sha(out) == before and not list(tmp_path.glob("*.partial*"))
    assert main(["simulate", "--hours", "0.01", "-o", str(out), "--force", "--quiet"]) == 0  # released: it writes
    assert Recording(out).complete and not lock_path(out).exists()


def test_two_simulations_into_one_file_leave_one_complete_recording(tmp_path):
    out = tmp_path / "same.mcap"
    procs = [subprocess.Popen(_cli("simulate", "--hours", "0.02", "-o", str(out), "--force", "--quiet", "--seed", s),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for s in ("1", "2")]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    assert any(rc == 0 for rc, _ in results), results
    for rc, err in results:
        if rc != 0:  # refused before any work (held), or it wrote after the other: never a corrupt file
            assert rc == 2 and "another process" in _one_line(err), err
    rec = Recording(out)
    assert rec.complete and len(rec.read().frames) > 0
    assert not list(tmp_path.glob("*.partial*")) and not lock_path(out).exists()


def test_sigterm_removes_the_partial_and_keeps_the_old_file(tmp_path):
    out = tmp_path / "old.mcap"
    out.write_bytes(b"the old file")
    p = subprocess.Popen(_cli("simulate", "--hours", "3", "-o", str(out), "--force", "--quiet"),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob("old.partial-*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert list(tmp_path.glob("old.partial-*.mcap")), "the simulation never started writing"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 143 and "terminated" in _one_line(err)
    assert out.read_bytes() == b"the old file" and not list(tmp_path.glob("*.partial*"))


def test_claim_checks_the_inode_and_release_removes_the_lock(tmp_path):
    out = tmp_path / "x.json"
    claim(out)
    claim(out)  # the process's own claim: nothing more
    assert lock_path(out).read_text().strip() == str(os.getpid())
    release(out)
    assert not lock_path(out).exists()
    release(out)  # nothing held: nothing done


def test_monitor_that_hears_nothing_leaves_no_file_and_says_so(tmp_path, capsys):
    new = tmp_path / "new.mcap"
    port = free_udp_port()
    assert main(["monitor", "--link", f"udpin:127.0.0.1:{port}", "-o", str(new), "--exit-after-idle", "0.5",
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "heard no telemetry" in _one_line(err) and "no recording written" in err
    assert not new.exists() and not lock_path(new).exists() and not list(tmp_path.glob("*.partial*"))
    old = tmp_path / "old.mcap"
    old.write_bytes(b"an earlier recording")
    assert main(["monitor", "--link", f"udpin:127.0.0.1:{port}", "-o", str(old), "--force",
                 "--exit-after-idle", "0.5", "--quiet"]) == 0
    assert "kept as it was" in _one_line(capsys.readouterr().err)
    assert old.read_bytes() == b"an earlier recording" and not list(tmp_path.glob("*.partial*"))


def test_a_port_another_monitor_listens_on_is_refused(capsys):
    port = free_udp_port()
    held = Link(f"udpin:127.0.0.1:{port}")
    try:
        assert main(["monitor", "--link", f"udpin:127.0.0.1:{port}", "--exit-after-idle", "0.5", "--quiet"]) == 2
        line = _one_line(capsys.readouterr().err)
        assert f"UDP port {port} is already in use" in line
    finally:
        held.close()


def test_hours_beyond_the_bound_and_a_full_disk_are_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "big.mcap"
    assert main(["simulate", "--hours", "1e6", "-o", str(out), "--quiet"]) == 2
    assert "240 h" in _one_line(capsys.readouterr().err) and not out.exists()
    with pytest.raises(OutputError, match="needs about .* MB free"):
        check_space(out, 10**18)
    check_space(out, 1000)  # a kilobyte fits


def test_a_recording_given_twice_is_refused(steady_recording, tmp_path, capsys):
    link = tmp_path / "again.mcap"
    link.symlink_to(steady_recording)
    for files in ([steady_recording, steady_recording], [steady_recording, link]):
        assert main(["batch", *map(str, files), "--json"]) == 2
        assert "given twice" in _one_line(capsys.readouterr().err)


def test_a_body_of_another_kind_is_refused(steady_recording, tmp_path, capsys):
    other = tmp_path / "five.toml"
    from streamest.config.builtin import builtin_path

    text = builtin_path("sloshsat.toml").read_text()
    assert text.count('name = "Y6"') == 1
    other.write_text(text.replace('name = "Y6"', 'name = "Y7"'))  # another accelerometer set
    assert main(["replay", str(steady_recording), "--body", str(other), "--quiet"]) == 2
    assert "another kind of body" in _one_line(capsys.readouterr().err)


@pytest.mark.skipif(not SHARED.is_dir(), reason="the measured tumbling-body data is not at ../shared/measured")
def test_a_tumbling_log_with_the_sloshsat_model_and_a_wrong_truth_file_are_refused(tmp_path, capsys):
    from streamest.config.builtin import builtin_path

    log = tmp_path / "final_calibration__device_only__LOG00132.mcap"
    assert main(["import-csv", str(SHARED / "final_calibration__device_only__LOG00132.csv.gz"), "--body", "tumbling_body",
                 "-o", str(log), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["replay", str(log), "--model", str(builtin_path("filter.toml")), "--quiet"]) == 2
    assert "built-in model of another kind of body" in _one_line(capsys.readouterr().err)
    wrong = tmp_path / "truth.toml"
    wrong.write_text(builtin_path("filter.toml").read_text())
    assert main(["tumbling-report", str(log), "--truth", str(wrong), "-o", str(tmp_path / "r"), "--quiet"]) == 2
    assert "not the tumbling-body dataset's truth file" in _one_line(capsys.readouterr().err)


def test_a_stalled_player_keeps_the_link_alive():
    """While play sends nothing for 0.5 s of wall time (a busy machine, a slow read) it sends a
    heartbeat of its own, so the monitor's idle timer does not end a pass that is still arriving."""
    from streamest.telemetry.mavlink.play import KeepAlive

    class Out:
        def __init__(self):
            self.sent = []

        def write(self, data):
            self.sent.append(data)

        def close(self):
            pass

    out = Out()
    ka = KeepAlive(out, idle_s=0.2)
    try:
        time.sleep(0.75)  # stalled: heartbeats flow
        stalled = ka.heartbeats
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:  # sending: no heartbeat needed
            ka.write(b"x")
            time.sleep(0.02)
        busy = ka.heartbeats - stalled
    finally:
        ka.close()
    assert stalled >= 2 and busy == 0, (stalled, busy)
    assert all(d == b"x" or d[0] == 0xFD for d in out.sent)  # MAVLink 2 heartbeats (magic 0xFD) and the packets
