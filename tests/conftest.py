"""Shared fixtures: the built-in body and world, and small simulated recordings (fixed seeds)."""

from __future__ import annotations

import pytest

import streamest
from streamest.config.body import load_body
from streamest.sim.world import load_world


@pytest.fixture(scope="session")
def body():
    return load_body()


@pytest.fixture(scope="session")
def world():
    return load_world()


@pytest.fixture(scope="session")
def steady_recording(tmp_path_factory):
    """Two minutes of the steady scenario (seed 5)."""
    path = tmp_path_factory.mktemp("rec") / "steady.mcap"
    streamest.simulate("steady", path, hours=120 / 3600, seed=5)
    return path


@pytest.fixture(scope="session")
def pass_recording(tmp_path_factory):
    """The first 5100 s of the pass scenario: a manoeuvre and the 8 s gap at 5000 s."""
    path = tmp_path_factory.mktemp("rec") / "pass.mcap"
    streamest.simulate("pass", path, hours=5100 / 3600)
    return path
