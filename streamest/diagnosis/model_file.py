"""The EKF model file the diagnosis writes: a base model with registry effects added to its state."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from ..config.builtin import builtin_path
from ..model import effects as fx


def declared(base: str | Path | None) -> list[str]:
    """The error terms (accel_terms and gyro_terms) a model file already declares."""
    src = Path(base) if base is not None else builtin_path("filter.toml")
    st = tomllib.loads(src.read_text())["state"]
    return list(st.get("accel_terms", [])) + list(st.get("gyro_terms", []))


def _set_list(text: str, key: str, values: list[str]) -> str:
    new = f"{key} = [" + ", ".join(f'"{v}"' for v in values) + "]"
    text, n = re.subn(rf"(?m)^{key}\s*=\s*\[[^\]]*\]", new, text, count=1)
    return text if n else text.replace("[state]\n", f"[state]\n{new}\n", 1)


def write_model(base: str | Path | None, effects: list[str], out: Path, priors: dict[str, float] | None = None) -> Path:
    """The model file `base` (None: the built-in) with `effects` added: accel effects to
    accel_terms, gyro effects to gyro_terms, each with the layout's default prior (10x the
    registry's realistic magnitude) unless `priors` gives its sigma."""
    src = Path(base) if base is not None else builtin_path("filter.toml")
    text = src.read_text()
    st = tomllib.loads(text)["state"]
    for name, sigma in (priors or {}).items():
        line = f"{name} = {float(sigma):.3e}"
        text, n = re.subn(rf"(?m)^{name}\s*=.*$", line, text, count=1) if "[initial_sigma]" in text else (text, 0)
        if n == 0:
            text = text.replace("[initial_sigma]", f"[initial_sigma]\n{line}", 1) if "[initial_sigma]" in text \
                else text + f"\n[initial_sigma]\n{line}\n"
    for key, target in (("accel_terms", "accel"), ("gyro_terms", "gyro")):
        old = list(st.get(key, []))
        add = [e for e in effects if fx.get(e).target == target and e not in old]
        if add:
            text = _set_list(text, key, old + add)
    out.write_text(f"# Written by streamest diagnose from {src.name}: added {', '.join(effects) or 'nothing'}.\n" + text)
    return out
