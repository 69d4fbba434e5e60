"""The wheel carries every subpackage and the built-in configuration, and an installed package finds it."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_carries_and_finds_the_builtin_config(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp_path), str(ROOT)],
                   check=True, capture_output=True)
    wheel = next(tmp_path.glob("streamest-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for scenario in (ROOT / "config" / "scenarios").glob("*.toml"):
        assert f"streamest/builtin_config/scenarios/{scenario.name}" in names
    assert "streamest/builtin_config/sloshsat.toml" in names
    # Every module of the source tree ships (pyproject lists the packages one by one).
    modules = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "streamest").rglob("*.py") if "__pycache__" not in p.parts)
    missing = [m for m in modules if m not in names]
    assert not missing, f"not in the wheel (add the package to pyproject.toml): {missing}"
    # ... and the data files the code opens: the MAVLink dialect's XML and the live page
    for data in ("streamest/telemetry/mavlink/mss.xml", "streamest/live/page.html", "streamest/builtin_config/monitor.toml"):
        assert data in names, data
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = "from streamest.config.builtin import config_dir; print(config_dir())"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env={"PYTHONPATH": str(site)},
                         check=True, capture_output=True, text=True).stdout.strip()
    assert Path(out) == site / "streamest" / "builtin_config"


def test_the_runtime_dependencies_hold_no_test_or_documentation_tools():
    """What `pip install .` brings is what the program needs (issue 39): allantools, which brought
    pytest and numpydoc, is a test extra only."""
    import tomllib

    meta = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
    names = {d.split(">")[0].split("=")[0].split("[")[0].strip().lower() for d in meta["dependencies"]}
    assert not names & {"pytest", "allantools", "sphinx", "numpydoc", "hypothesis", "sympy", "playwright"}, names
    assert "allantools>=2019.9" in meta["optional-dependencies"]["test"]
