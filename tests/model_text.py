"""The built-in filter.toml with its [state] term lists replaced: every replacement must match once."""

from __future__ import annotations

import re

from streamest.config.builtin import builtin_path


def filter_text(accel_terms: list[str] | None = None, gyro_terms: list[str] | None = None,
                extra_state: str = "", accel_extra: tuple[str, ...] = ()) -> str:
    """filter.toml's text with accel_terms / gyro_terms set (None: kept), accel_extra appended to
    accel_terms, and lines added to [state]."""
    text = builtin_path("filter.toml").read_text()
    if accel_extra:
        accel_terms = list(accel_terms if accel_terms is not None else default_terms("accel_terms")) + list(accel_extra)
    for key, value in (("accel_terms", accel_terms), ("gyro_terms", gyro_terms)):
        pattern = re.compile(rf"^{key} = \[[^\]]*\]$", re.M)
        assert len(pattern.findall(text)) == 1, f"filter.toml has no single [state] {key} line"
        if value is not None:
            text = pattern.sub(f"{key} = " + "[" + ", ".join(f'"{v}"' for v in value) + "]", text)
    if extra_state:
        text = text.replace("[state]\n", "[state]\n" + extra_state.rstrip("\n") + "\n", 1)
    return text


def default_terms(key: str) -> list[str]:
    """The built-in filter's accel_terms or gyro_terms."""
    m = re.search(rf"^{key} = \[([^\]]*)\]$", builtin_path("filter.toml").read_text(), re.M)
    return [s.strip().strip('"') for s in m.group(1).split(",") if s.strip()]


EQ20_TERMS = ["temperature", "box_temperature", "hpt", "bus_voltage_dip"]


HARDWARE_TERMS = ("accel_misalignment", "accel_misalignment_2", "gyro_scale", "gyro_misalignment", "gyro_misalignment_2")


def ideal_unit_filter(folder, name: str = "ideal_unit_filter.toml", accel_extra: tuple[str, ...] = ()):
    """A model file for the ideal unit: the built-in filter without the misalignment and gyro-scale
    terms it carries for a real one (the model the diagnosis tests add a single effect to)."""
    from pathlib import Path

    p = Path(folder) / name
    text = filter_text(EQ20_TERMS, [], accel_extra=accel_extra)
    # Their priors go too: a term added back takes the registry's 10x its realistic magnitude.
    for term in HARDWARE_TERMS:
        text = re.sub(rf"^{term} = .*\n", "", text, flags=re.M)
    p.write_text(text)
    return p
