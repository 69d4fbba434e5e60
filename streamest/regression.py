"""Replay regression: recorded passes with their expected results (replay/<case>/), compared
number by number, like PX4's change-indicator test. `streamest regress` runs the cases;
`streamest regress --accept` records the current results as the new expectation (for an
intended change; commit the new expected.json with the change that explains it).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np

from . import estimators
from .config.tables import ConfigError
from .serialise import json_safe

EXPECTED = "expected.json"


def cases_dir(root: str | Path | None = None) -> Path:
    """The folder of replay cases: `root`, else the source tree's replay/ (beside the package), else ./replay.

    The cases are recordings of the repository, not of the installed package: after `pip install .`
    run `streamest regress` from the checkout, or point it at the folder."""
    if root is not None:
        return Path(root)
    beside = Path(__file__).resolve().parents[1] / "replay"
    return beside if beside.is_dir() else Path.cwd() / "replay"


def find_cases(names: list[str] | None = None, root: str | Path | None = None) -> list[Path]:
    """Case folders (those with a case.toml), all or the named ones."""
    root = cases_dir(root)
    found = sorted(p.parent for p in root.glob("*/case.toml"))
    if names:
        by_name = {p.name: p for p in found}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise ConfigError(f"unknown replay case(s) {', '.join(missing)}; known: {', '.join(by_name) or 'none'}")
        found = [by_name[n] for n in names]
    return found


def _load_case(case: Path) -> dict:
    try:
        spec = tomllib.loads((case / "case.toml").read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{case / 'case.toml'}: {exc}") from None
    if spec.get("kind") not in estimators.names():
        raise ConfigError(f"{case / 'case.toml'}: kind: the estimator, one of {', '.join(estimators.names())}; "
                          f"got {spec.get('kind')!r}")
    return spec


def _run_causal(case: Path, spec: dict) -> dict:
    """A causal estimator's summary and its first estimate trace every `trace_every_s` seconds."""
    (rec_name,) = spec["recordings"]
    r = estimators.run(spec["kind"], [case / rec_name])
    res = dict(r.summary)
    res.pop("model", None)
    tr = next(iter(r.traces.values()))
    t = tr.t_s
    every = float(spec.get("trace_every_s", 10.0))
    pick = np.flatnonzero(np.diff(np.floor(t / every), prepend=-1) > 0)
    res["trace"] = {"t_s": t[pick].tolist(), "names": list(tr.names),
                    "value": tr.value[pick].tolist(), "sigma": tr.sigma[pick].tolist()}
    return json.loads(json.dumps(json_safe(res)))


def run_case(case: Path) -> dict:
    """The current results of a case (what expected.json would hold)."""
    spec = _load_case(case)
    if estimators.get(spec["kind"]).causal:
        return _run_causal(case, spec)
    res = json.loads(json.dumps(json_safe(estimators.run(spec["kind"], [case / r for r in spec["recordings"]]).summary)))
    res.pop("sources", None)  # paths differ between checkouts
    for p in res.get("preprocessing", []):
        p.pop("source", None)
    for iv in res.get("intervals", []):
        iv.pop("source", None)
    for g in res.get("inertia", {}).get("groups", []):
        g.pop("source", None)
    for g in res.get("gyro_check", []):
        g.pop("source", None)
    for o in res.get("leak", {}).get("tank_openings", []):
        o.pop("source", None)
        if o.get("jump"):
            o["jump"].pop("source", None)
    return json.loads(json.dumps(res))


def compare(actual, expected, rtol: float, atol: float, path: str = "") -> list[str]:
    """Every difference beyond the tolerance, as 'key.path: expected X, got Y'."""
    out: list[str] = []
    if isinstance(expected, dict) and isinstance(actual, dict):
        if "value" in expected and "sigma" in expected and "value" in actual:
            # An estimate with its sigma: round-off that moves it by rtol of its own uncertainty is
            # no change (another CPU moved a scale factor near zero by 1e-8 of itself, 2.5e-12 sigma).
            out += _compare_scaled(actual["value"], expected["value"], expected["sigma"], rtol, atol, f"{path}value.")
            expected = {k: v for k, v in expected.items() if k != "value"}
            actual = {k: v for k, v in actual.items() if k != "value"}
        for k in sorted(set(expected) | set(actual)):
            if k not in actual:
                out.append(f"{path}{k}: missing")
            elif k not in expected:
                out.append(f"{path}{k}: new key")
            else:
                out += compare(actual[k], expected[k], rtol, atol, f"{path}{k}.")
    elif isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            out.append(f"{path[:-1]}: {len(expected)} items expected, got {len(actual)}")
        if path.endswith("singular_values.") and expected:
            # An SVD is backward stable: each singular value's round-off is relative to the largest
            # (Eq. 18's smallest is 3e-7 of it; another LAPACK build moved it by 1e-5 of itself).
            atol = max(atol, rtol * max(abs(float(e)) for e in expected))
        for i, (a, e) in enumerate(zip(actual, expected)):
            out += compare(a, e, rtol, atol, f"{path}{i}.")
    elif isinstance(expected, (int, float)) and isinstance(actual, (int, float)) and not isinstance(expected, bool):
        if not np.isclose(actual, expected, rtol=rtol, atol=atol):
            out.append(f"{path[:-1]}: expected {expected!r}, got {actual!r}")
    elif actual != expected:
        out.append(f"{path[:-1]}: expected {expected!r}, got {actual!r}")
    return out


def _compare_scaled(actual, expected, sigma, rtol: float, atol: float, path: str) -> list[str]:
    """compare() of an estimate whose absolute tolerance is rtol times its sigma, element by element."""
    if isinstance(expected, list) and isinstance(actual, list) and isinstance(sigma, list) and len(sigma) == len(expected):
        if len(expected) != len(actual):
            return [f"{path[:-1]}: {len(expected)} items expected, got {len(actual)}"]
        out = []
        for i, (a, e, sg) in enumerate(zip(actual, expected, sigma)):
            out += _compare_scaled(a, e, sg, rtol, atol, f"{path}{i}.")
        return out
    if isinstance(sigma, (int, float)) and not isinstance(sigma, bool) and np.isfinite(sigma):
        atol = max(atol, rtol * abs(float(sigma)))
    return compare(actual, expected, rtol, atol, path)


def check(case: Path) -> list[str]:
    """Differences of a case's current results from its expectation."""
    spec = _load_case(case)
    exp_path = case / EXPECTED
    if not exp_path.is_file():
        raise ConfigError(f"{exp_path}: no expectation yet; run `streamest regress --accept {case.name}`")
    return compare(run_case(case), json.loads(exp_path.read_text()), float(spec.get("rtol", 1e-9)),
                   float(spec.get("atol", 1e-15)))


def accept(case: Path) -> Path:
    """Record the current results as the case's expectation."""
    out = case / EXPECTED
    out.write_text(json.dumps(run_case(case), indent=1, sort_keys=True) + "\n")
    return out
