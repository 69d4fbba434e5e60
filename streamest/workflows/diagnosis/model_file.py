"""The EKF model file the diagnosis writes: a base model with registry effects added to its state."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from ...config.builtin import builtin_path
from ... import effects as fx


ROTOR = "internal_rotor:"  # an internal rotor on an auxiliary channel (diagnosis/ekf_path.py)
ROTOR_BLOCK = "rotor_momentum_kg_m2"
ROTOR_PRIOR_KG_M2 = 1.0e-5  # without a rotor_momentum_kg_m2 prior in the model file: 10x a small flywheel's


def _load(base: str | Path | None) -> dict:
    src = Path(base) if base is not None else builtin_path("filter.toml")
    return tomllib.loads(src.read_text())


def declared(base: str | Path | None) -> list[str]:
    """The error terms (accel_terms and gyro_terms) a model file already declares."""
    st = _load(base)["state"]
    return list(st.get("accel_terms", [])) + list(st.get("gyro_terms", []))


def rotor_channel(base: str | Path | None) -> str | None:
    """The auxiliary channel of the model file's internal rotor, None without one."""
    return _load(base).get("rotor", {}).get("channel")


def rotor_prior(base: str | Path | None) -> float:
    """The prior sigma a model file gives an internal rotor's k (kg m^2), per component."""
    return float(_load(base).get("initial_sigma", {}).get(ROTOR_BLOCK, ROTOR_PRIOR_KG_M2))


def _set_list(text: str, key: str, values: list[str]) -> str:
    new = f"{key} = [" + ", ".join(f'"{v}"' for v in values) + "]"
    text, n = re.subn(rf"(?m)^{key}\s*=\s*\[[^\]]*\]", new, text, count=1)
    return text if n else text.replace("[state]\n", f"[state]\n{new}\n", 1)


def write_model(base: str | Path | None, effects: list[str], out: Path, priors: dict[str, float] | None = None,
                known_torque: dict[str, float] | None = None,
                process_noise: dict[str, list[float]] | None = None) -> Path:
    """The model file `base` (None: the built-in) with `effects` added: accel effects to
    accel_terms, gyro effects to gyro_terms, each with the layout's default prior (10x the
    registry's realistic magnitude) unless `priors` gives its sigma; an internal rotor
    (internal_rotor:<channel>) as the state block rotor_momentum_kg_m2 and a [rotor] table;
    torque effects with their coefficients (`known_torque`) to a [known_torque] table; traced
    terms (effects/traced.py) to accel_terms or torque_terms; `process_noise` (block -> density per
    element) replaces a block's random-walk density in [process_noise_density]."""
    src = Path(base) if base is not None else builtin_path("filter.toml")
    text = src.read_text()
    st = tomllib.loads(text)["state"]
    for name, sigma in (priors or {}).items():
        line = f"{ROTOR_BLOCK if name.startswith(ROTOR) else name} = {float(sigma):.3e}"
        key = line.split(" = ")[0]
        text, n = re.subn(rf"(?m)^{key}\s*=.*$", line, text, count=1) if "[initial_sigma]" in text else (text, 0)
        if n == 0:
            text = text.replace("[initial_sigma]", f"[initial_sigma]\n{line}", 1) if "[initial_sigma]" in text \
                else text + f"\n[initial_sigma]\n{line}\n"
    rotors = [e[len(ROTOR):] for e in effects if e.startswith(ROTOR)]
    effects_reg = [e for e in effects if not e.startswith(ROTOR)]
    for key, target in (("accel_terms", "accel"), ("gyro_terms", "gyro"), ("torque_terms", "torque")):
        old = list(st.get(key, []))
        add = [e for e in effects_reg if fx.get(e).target == target and e not in old
               and (target != "torque" or fx.traced.is_traced(e))]
        if add:
            text = _set_list(text, key, old + add)
    if rotors:
        if len(rotors) > 1 or "rotor" in tomllib.loads(text):
            raise ValueError(f"{src}: one internal rotor per model file (asked for {', '.join(rotors)})")
        blocks = list(st["blocks"])
        if ROTOR_BLOCK not in blocks:
            text = _set_list(text, "blocks", blocks + [ROTOR_BLOCK])
        if not re.search(rf"(?m)^{ROTOR_BLOCK}\s*=", text.split("[initial_sigma]", 1)[-1]):
            text = text.replace("[initial_sigma]", f"[initial_sigma]\n{ROTOR_BLOCK} = {ROTOR_PRIOR_KG_M2:.3e}", 1)
        text += f'\n[rotor]  # added by streamest diagnose: h = k w, k = rotor_momentum_kg_m2 in the state\nchannel = "{rotors[0]}"\n'
    if known_torque:
        have = tomllib.loads(text).get("known_torque", {})
        clash = sorted(set(have) & set(known_torque))
        if clash:
            raise ValueError(f"{src}: [known_torque] already has {', '.join(clash)}")
        lines = "".join(f"{k} = {float(v):.6e}  # {fx.get(k).unit}\n" for k, v in known_torque.items())
        if "known_torque" in tomllib.loads(text):
            text = re.sub(r"(?m)^\[known_torque\][^\n]*\n", lambda m: m.group(0) + lines, text, count=1)
        else:
            text += f"\n[known_torque]  # added by streamest diagnose: torque laws found, the EKF's torque drifts by them\n{lines}"
    for block, dens in (process_noise or {}).items():
        line = f"{block} = [" + ", ".join(f"{float(v):.3e}" for v in dens) + "]"
        if "[process_noise_density]" not in text:
            text += "\n[process_noise_density]\n"
        body = text.split("[process_noise_density]", 1)
        tail, n = re.subn(rf"(?m)^{block}\s*=.*$", line, body[1], count=1)
        if n == 0:
            tail = f"\n{line}" + tail
        text = body[0] + "[process_noise_density]" + tail
    added = [*effects, *(known_torque or {}), *(f"{b} random walk" for b in (process_noise or {}))]
    out.write_text(f"# Written by streamest diagnose from {src.name}: added {', '.join(added) or 'nothing'}.\n" + text)
    return out
