"""Property-based fuzzing of the decoders, a bounded number of cases each (derandomized, so a run is
repeatable): random and mutated MCAP files, MAVLink streams (random, mutated, cut anywhere), CSV
logs and TOML configuration. Each case is accepted or refused with a one-line error naming the
file; any other exception fails. The long run is benchmarks/fuzz_decoders.py."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fuzz_targets as F

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _mutated(name: str, i: int, seed: int) -> bytes:
    seeds = F.TARGETS[name][1]()
    return F.mutate(seeds[i % len(seeds)], np.random.default_rng(seed), F.TARGETS[name][2])


@FUZZ
@given(i=st.integers(0, 1), seed=st.integers(0, 2**32 - 1))
def test_mcap_reader_mutated(i, seed):
    assert F.mcap_target(_mutated("mcap", i, seed)) in ("accepted", "refused")


@FUZZ
@given(data=st.binary(max_size=4096), magic=st.booleans())
def test_mcap_reader_random(data, magic):
    assert F.mcap_target((b"\x89MCAP0\r\n" if magic else b"") + data) in ("accepted", "refused")


@FUZZ
@given(i=st.integers(0, 1), seed=st.integers(0, 2**32 - 1), cut=st.integers(0, 600))
def test_mavlink_parser_mutated_and_cut_anywhere(i, seed, cut):
    assert F.mavlink_target(_mutated("mavlink", i, seed), cut) == "accepted"


@FUZZ
@given(data=st.binary(max_size=2048), cut=st.integers(0, 2048))
def test_mavlink_parser_random(data, cut):
    assert F.mavlink_target(b"\xfd" + data, cut) == "accepted"


@FUZZ
@given(i=st.integers(0, 1), seed=st.integers(0, 2**32 - 1))
def test_csv_importer_mutated(i, seed):
    assert F.csv_target(_mutated("csv", i, seed)) in ("accepted", "refused")


@FUZZ
@given(text=st.text(alphabet=st.sampled_from(list("0123456789.,-e\n time_us acc_x_m_s2 nan")), max_size=600))
def test_csv_importer_random(text):
    assert F.csv_target(text.encode()) in ("accepted", "refused")


@FUZZ
@given(i=st.integers(0, len(F.TOML_FILES)), seed=st.integers(0, 2**32 - 1))
def test_toml_loaders_mutated(i, seed):
    assert F.toml_target(_mutated("toml", i, seed), F.TOML_LOADER[i]) in ("accepted", "refused")


@FUZZ
@given(data=st.binary(max_size=512), which=st.integers(0, 5))
def test_toml_loaders_random(data, which):
    assert F.toml_target(data, which) in ("accepted", "refused")
