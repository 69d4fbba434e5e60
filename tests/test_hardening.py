"""Bad input as a new user gives it: a one-line error and exit 2 (or a warning with the good data
kept), never a lost, truncated or overwritten file that was there before the command."""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import socket
import warnings
from pathlib import Path

import pytest

import streamest
from streamest import api
from streamest.cli import main
from streamest.config.builtin import builtin_path
from streamest.config.tables import ConfigError
from streamest import effects as fx
from streamest.outputs import OutputError, RenderWarning, partial_path, write_report
from streamest.telemetry.csv_import import CsvRecoveryWarning

TUMBLING = str(builtin_path("tumbling_body.toml"))


def _sha(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def _error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"streamest {command}: error: "), err
    return err[0]


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """36 s of the steady scenario (seed 3)."""
    p = tmp_path_factory.mktemp("hard") / "small.mcap"
    streamest.simulate("steady", p, hours=0.01, seed=3)
    return p


# -- outputs ------------------------------------------------------------------------------------
def test_output_that_is_the_input_is_refused(small, tmp_path, capsys):
    before = _sha(small)
    assert main(["replay", str(small), "-o", str(small)]) == 2
    assert "is the input" in _error_line(capsys, "replay")
    link = tmp_path / "hardlink.mcap"  # the same inode under another name
    os.link(small, link)
    assert main(["replay", str(small), "-o", str(link), "--force"]) == 2
    assert "is the input" in _error_line(capsys, "replay")
    assert _sha(small) == before


def test_import_csv_never_overwrites_its_log(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("time_us,acc_x_m_s2\n1,0\n")
    before = _sha(log)
    assert main(["import-csv", str(log), "--body", TUMBLING, "-o", str(log)]) == 2
    assert "is the input" in _error_line(capsys, "import-csv")
    assert _sha(log) == before


def test_existing_output_needs_force_and_is_replaced_only_when_complete(small, tmp_path, capsys):
    out = tmp_path / "est.mcap"
    out.write_bytes(b"precious")
    assert main(["replay", str(small), "-o", str(out), "--quiet"]) == 2
    assert "--force" in _error_line(capsys, "replay")
    assert out.read_bytes() == b"precious"

    def boom(_frac: float) -> None:
        raise RuntimeError("killed mid-simulation")

    with pytest.raises(RuntimeError):
        api.simulate("steady", out, hours=0.01, seed=3, force=True, progress=boom)
    assert out.read_bytes() == b"precious" and not partial_path(out).exists()
    assert main(["replay", str(small), "-o", str(out), "--quiet", "--force"]) == 0
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


@pytest.mark.parametrize("target", ["folder", "missing", "file-as-folder"])
def test_unwritable_outputs_fail_before_any_work(small, tmp_path, capsys, monkeypatch, target):
    import streamest.workflows.compare as compare_mod
    import streamest.sim.simulator as simulator_mod

    def never(*_a, **_k):
        raise AssertionError("computed before the output was checked")

    monkeypatch.setattr(compare_mod, "compare", never)
    monkeypatch.setattr(simulator_mod.Simulator, "run", never)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    if target == "folder":
        assert main(["simulate", "--hours", "0.01", "-o", str(tmp_path)]) == 2
        assert "is a folder" in _error_line(capsys, "simulate")
    elif target == "missing":
        assert main(["simulate", "--hours", "0.01", "-o", str(tmp_path / "no" / "x.mcap")]) == 2
        assert "does not exist" in _error_line(capsys, "simulate")
    else:
        assert main(["compare", str(small), "-o", str(blocker / "report")]) == 2
        assert "cannot create the folder" in _error_line(capsys, "compare")
        assert main(["compare", str(small), "-o", str(blocker)]) == 2
        assert "is a file" in _error_line(capsys, "compare")


def test_report_folder_with_earlier_results_needs_force(small, tmp_path, capsys):
    (tmp_path / "diagnose.json").write_text("{}")
    assert main(["diagnose", str(small), "-o", str(tmp_path), "--batch-only", "--quiet"]) == 2
    assert "diagnose.json" in _error_line(capsys, "diagnose")
    assert (tmp_path / "diagnose.json").read_text() == "{}"


def test_monitor_never_truncates_an_existing_recording(small, tmp_path, capsys):
    out = tmp_path / "live.mcap"
    out.write_bytes(small.read_bytes())
    before = _sha(out)
    assert main(["monitor", "-o", str(out), "--exit-after-idle", "0.2", "--quiet"]) == 2
    assert "--force" in _error_line(capsys, "monitor")
    # with --force but a monitor that fails to start, or hears nothing: the old recording stays
    assert main(["monitor", "-o", str(out), "--force", "--model", str(tmp_path / "none.toml"), "--quiet"]) == 2
    capsys.readouterr()
    res = api.monitor("udpin:127.0.0.1:0", out, force=True, stop=lambda: True)
    assert "output" not in res and _sha(out) == before and not partial_path(out).exists()


# -- values ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e9"])
def test_effect_values_are_checked_where_parsed(tmp_path, capsys, value):
    out = tmp_path / "x.mcap"
    assert main(["simulate", "--hours", "0.01", "--effect", f"accel_misalignment:X3={value}", "-o", str(out)]) == 2
    line = _error_line(capsys, "simulate")
    assert ("not a finite number" in line) if value != "1e9" else ("--allow-extreme" in line)
    assert not out.exists()


def test_allow_extreme_lets_a_large_value_through_but_never_nan():
    assert fx.parse_spec("accel_misalignment:X3=1e9", allow_extreme=True).value == 1e9
    with pytest.raises(ValueError, match="finite"):
        fx.parse_spec("accel_misalignment:X3=nan", allow_extreme=True)
    assert all(e["plausible_max"] >= 10 * abs(e["default"]) for e in fx.listing())


@pytest.mark.parametrize("argv", [["simulate", "--hours", "nan"], ["simulate", "--hours", "-1"],
                                  ["play", "x.mcap", "--speed", "inf"], ["monitor", "--web", "70000"],
                                  ["monitor", "--foxglove", "-1"], ["campaign", "s.toml", "-o", "d", "--workers", "0"]])
def test_bad_numbers_are_refused_by_the_parser(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "error: argument" in capsys.readouterr().err


# -- links and ports --------------------------------------------------------------------------------
@pytest.mark.parametrize("link, words", [("udpout:999.1.1.1:1", "does not resolve"), ("udpin:127.0.0.1:14550", "listens"),
                                         ("udpout:127.0.0.1:99999", "out of range"), ("nonsense", "expected one of")])
def test_play_refuses_a_link_it_cannot_send_on(small, capsys, link, words):
    assert main(["play", str(small), "--link", link, "--quiet"]) == 2
    assert words in _error_line(capsys, "play")


@pytest.mark.parametrize("start, end, words", [("500", "100", "not before"), ("5000", None, "after the recording's end")])
def test_play_refuses_an_empty_time_range(small, capsys, start, end, words):
    argv = ["play", str(small), "--start", start, "--quiet"] + (["--end", end] if end else [])
    assert main(argv) == 2
    assert words in _error_line(capsys, "play")


def test_monitor_port_errors_are_one_line(capsys):
    assert main(["monitor", "--link", "udpin:127.0.0.1:99999", "--quiet"]) == 2
    assert "out of range" in _error_line(capsys, "monitor")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        for flag in ("--web", "--foxglove"):
            assert main(["monitor", flag, str(port), "--exit-after-idle", "0.2", "--quiet"]) == 2
            assert f"{flag} {port}: cannot serve" in _error_line(capsys, "monitor")


# -- specs and configuration ------------------------------------------------------------------------
def test_campaign_spec_refuses_unknown_tables(tmp_path):
    from streamest.workflows.campaigns.spec import load

    spec = tmp_path / "s.toml"
    spec.write_text('[campaign]\nrun = "replay"\nscenarios = ["steady"]\n[casess]\nclean = []\n')
    with pytest.raises(ConfigError, match=r"s\.toml: casess: unknown table"):
        load(spec)


def test_a_toml_that_is_not_text_is_a_config_error(tmp_path):
    from streamest.config.body import load_body

    p = tmp_path / "b.toml"
    p.write_bytes(b"[body]\nname = \"\xff\xfe\"\n")
    with pytest.raises(ConfigError, match=r"b\.toml: not UTF-8"):
        load_body(p)


# -- good data kept -------------------------------------------------------------------------------------
def _log_rows(n: int) -> str:
    lsb = 0.0047900390625
    head = "time_us,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,flywheel_rad_s"
    rows = [f"{1000 + 248 * i},0.1,0.2,0.3,{(i % 7) * lsb:.6f},{-3 * lsb:.6f},{2 * lsb:.6f},{10.0 + i:.2f}"
            for i in range(n)]
    return head + "\n" + "\n".join(rows) + "\n"


def test_csv_with_a_cut_last_line_keeps_the_complete_rows(tmp_path):
    from streamest.telemetry.csv_import import load_column_map, read_csv
    from streamest.config.body import load_body

    body = load_body(TUMBLING)
    cmap = load_column_map(TUMBLING, body)
    text = _log_rows(50)
    cut = tmp_path / "cut.csv"
    cut.write_text(text[:-12])  # the last row loses its end, as a logger killed mid-write leaves it
    with pytest.warns(CsvRecoveryWarning, match=r"cut\.csv: the last line \(line 51\) is cut off.*kept the 49"):
        log = read_csv(cut, body, cmap)
    assert len(log.t_s) == 49
    gz = tmp_path / "cut.csv.gz"
    gz.write_bytes(gzip.compress(text.encode())[:-20])  # the gzip stream cut: its trailer and last block
    with pytest.warns(CsvRecoveryWarning, match=r"gzip stream is cut off"):
        log = read_csv(gz, body, cmap)
    assert 0 < len(log.t_s) < 50
    whole = tmp_path / "whole.csv"  # a last line without a newline that is whole is kept
    whole.write_text(text.rstrip("\n"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(read_csv(whole, body, cmap).t_s) == 50


@pytest.fixture(scope="module")
def cut_recording(tmp_path_factory) -> Path:
    """Six minutes of the steady scenario cut at a fifth of its bytes, inside its first chunk (the
    chunk's housekeeping comes first: a tenth of the bytes only just reached its first frames)."""
    d = tmp_path_factory.mktemp("cut")
    src = d / "pass.mcap"
    streamest.simulate("steady", src, hours=0.1, seed=2)  # one 1 MiB chunk and the start of the next
    cut = d / "cut.mcap"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size // 5])
    return cut


def test_recording_cut_inside_its_first_chunk_gives_the_frames_before_the_cut(cut_recording, capsys):
    cut = cut_recording
    assert main(["info", str(cut), "--json"]) == 0

    out = capsys.readouterr()
    d = json.loads(out.out)
    assert d["frames"] > 500, "the readable start of the cut chunk holds its frames (some of 10800)"
    assert out.err.count("\n") == 1 and out.err.startswith("warning: ") and "truncated recording" in out.err
    assert main(["replay", str(cut), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: ") == 1 and "Recording(" not in err, "one one-line warning, no source lines"


# -- reports ------------------------------------------------------------------------------------------------
def test_report_writes_json_first_and_renders_undetermined_values_as_a_dash(tmp_path):
    res = {"limit": None, "sigma": 2.5e-6}

    def page(r: dict) -> str:
        return f"limit {r['limit']:.1e}, sigma {r['sigma']:.1e}\n"

    out = write_report(tmp_path, dict(res), "r.json", {"report.md": page})
    assert (tmp_path / "report.md").read_text() == "limit —, sigma 2.5e-06\n"
    assert "render_errors" not in out["outputs"]

    def broken(_r: dict) -> str:
        raise KeyError("a key the page wants")

    (tmp_path / "x").mkdir()
    with pytest.warns(RenderWarning, match=r"could not render report\.md.*the results are in"):
        out = write_report(tmp_path / "x", dict(res), "r.json", {"report.md": broken})
    assert json.loads((tmp_path / "x" / "r.json").read_text())["sigma"] == 2.5e-6
    assert out["outputs"]["render_errors"]


def test_check_output_error_is_one_line(tmp_path):
    from streamest.outputs import check_dir, check_file

    (tmp_path / "f").write_text("x")
    for call in (lambda: check_file(tmp_path / "f"), lambda: check_dir(tmp_path / "f")):
        with pytest.raises(OutputError) as e:
            call()
        assert "\n" not in str(e.value) and str(tmp_path / "f") in str(e.value)


def _writing_commands(small: Path, tmp: Path, out: str) -> dict[str, list[str]]:
    log = tmp / "log.csv"
    log.write_text(_log_rows(50))
    spec = tmp / "spec.toml"
    spec.write_text('[campaign]\nrun = "replay"\nscenarios = ["steady"]\nhours = 0.01\n')
    return {"simulate": ["simulate", "--hours", "0.01", "-o", out], "replay": ["replay", str(small), "-o", out],
            "import-csv": ["import-csv", str(log), "--body", TUMBLING, "-o", out],
            "monitor": ["monitor", "-o", out, "--exit-after-idle", "0.2", "--quiet"],
            "batch": ["batch", str(small), "-o", out, "--quiet"], "compare": ["compare", str(small), "-o", out, "--quiet"],
            "diagnose": ["diagnose", str(small), "-o", out, "--quiet"], "demo": ["demo", "-o", out],
            "campaign": ["campaign", str(spec), "-o", out, "--quiet"],
            "tumbling-report": ["tumbling-report", str(small), "--truth", str(spec), "-o", out]}


FILE_OUTPUTS = ("simulate", "replay", "import-csv", "monitor")


@pytest.mark.parametrize("command", ["simulate", "replay", "import-csv", "monitor", "batch", "compare", "diagnose",
                                     "demo", "campaign", "tumbling-report"])
def test_every_writing_command_refuses_the_wrong_kind_of_output_at_once(small, tmp_path, capsys, command):
    """A folder for a file, a file for a folder: one line, exit 2, and the file or folder as it was."""
    folder, file = tmp_path / "existing_folder", tmp_path / "existing_file"
    folder.mkdir()
    file.write_text("keep")
    wrong = folder if command in FILE_OUTPUTS else file
    assert main(_writing_commands(small, tmp_path, str(wrong))[command]) == 2
    line = _error_line(capsys, command)
    assert ("is a folder" if command in FILE_OUTPUTS else "is a file") in line
    assert file.read_text() == "keep" and not any(folder.iterdir())


@pytest.fixture(scope="module")
def read_only(tmp_path_factory):
    """A read-only filesystem (a tmpfs mounted ro, as root can); skipped where mounting is not allowed."""
    import subprocess

    d = tmp_path_factory.mktemp("ro")
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(d)],
                                           capture_output=True).returncode != 0:
        pytest.skip("mounting a read-only tmpfs needs root (and mount) on this machine")
    yield d
    subprocess.run(["umount", str(d)], capture_output=True)


@pytest.mark.parametrize("command", ["simulate", "replay", "import-csv", "monitor", "batch", "compare", "diagnose",
                                     "demo", "campaign", "tumbling-report"])
def test_every_writing_command_on_a_read_only_disk_is_one_line(small, tmp_path, capsys, read_only, command):
    out = read_only / ("out.mcap" if command in FILE_OUTPUTS else "report")
    assert main(_writing_commands(small, tmp_path, str(out))[command]) == 2
    line = _error_line(capsys, command)
    assert "Read-only file system" in line, line


def test_play_of_a_truncated_recording_warns_in_one_line(cut_recording, capsys):
    assert main(["play", str(cut_recording), "--link", "udpout:127.0.0.1:9", "--speed", "1000", "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: ") and "truncated recording" in err[0], err
