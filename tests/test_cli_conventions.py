"""CLI conventions (issue 39): --quiet and --json wherever a command prints, every -o default in --help."""

import json

import pytest

from streamest.cli import build_parser, main


def test_regress_takes_json_and_quiet(capsys, tmp_path):
    assert main(["regress", "--json", "--cases-dir", str(tmp_path)]) == 2  # no cases: one line, not a traceback
    assert "no replay cases" in capsys.readouterr().err
    assert main(["regress", "ekf_case1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["changed"] == 0 and out["cases"][0]["case"] == "ekf_case1" and out["cases"][0]["status"] == "unchanged"
    assert main(["regress", "ekf_case1", "--quiet"]) == 0
    assert capsys.readouterr().out == ""  # quiet: only differences print


def test_info_takes_quiet(steady_recording, capsys):
    assert main(["info", str(steady_recording), "--quiet"]) == 0
    assert "frames" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["simulate", "batch", "replay", "diagnose", "monitor", "import-csv",
                                     "tumbling-report", "demo"])
def test_every_output_option_states_its_default(command, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    opt = text[text.index(", --output"):]  # the option's own help, not the usage line
    assert "default" in opt[:200], opt[:200]


@pytest.mark.parametrize("argv", [["simulate", "--hours", "-1"], ["play", "x.mcap", "--speed", "0"], ["replay"],
                                  ["no-such-command"]])
def test_a_usage_error_is_one_line(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1 and "error:" in err and "--help" in err
