"""A campaign spec (TOML) and its expansion into tasks, each with a key derived from its full definition.

    [campaign]
    name = "ekf-consistency"
    run = "replay"                 # replay | batch | diagnose | compare, per task
    scenarios = ["steady"]         # built-in names or TOML paths (relative to the spec) ...
    hours = 1.0                    # ... each cut to this length (optional)
    seeds = 20                     # 1..20, or a list [3, 7, 11]; first_seed moves the range
    draw_truth = false             # replay: each seed's world draws its calibration errors from the prior
    ideal = false                  # the ideal unit (default: a real one, drawn per seed: sim/hardware.py)
    plugins = "../tests/blind_effects.py"  # effects outside the registry the cases may name (a module
                                   # defining plugins() -> {name: Effect}: simulated, never estimated)
    recordings = ["passes/*.mcap"] # ... or existing recordings (globs, relative to the spec) instead

    [cases]                        # named sets of undeclared extra effects (default: clean = [])
    clean = []
    tilt_Y1 = ["accel_misalignment:Y1=2e-3"]

    [settings]                     # named estimator settings (default: default = {})
    default = {}
    wide = { model = "wide_filter.toml" }

Tasks are scenarios x cases x settings x seeds (or recordings x settings). A task's key hashes its
definition with the content of every file it names (scenario, model, recording) and the package
version, so editing a file re-runs exactly the tasks that use it. The simulation seed of a task is
the spec's seed: every case and setting of a seed sees the same noise (paired comparisons).
"""

from __future__ import annotations

import importlib.util
import glob
import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ...version import __version__
from ...config.builtin import builtin_path
from ...config.tables import ConfigError, Table
from ... import effects as fx

RUNS = ("replay", "batch", "diagnose", "compare", "trace")
TABLES = ("campaign", "cases", "settings")


@dataclass(frozen=True)
class Task:
    """One unit of work: what to simulate (or read), which estimator to run, with what setting."""

    run: str
    seed: int | None = None
    scenario: str | None = None  # a built-in name or an absolute TOML path
    hours: float | None = None
    case: str = "clean"
    effects: tuple[str, ...] = ()
    setting: str = "default"
    model: str | None = None  # absolute path of the EKF model file, None: built-in
    draw_truth: bool = False
    ideal: bool = False  # the simulated unit: ideal, or drawn per seed (sim/hardware.py)
    recording: str | None = None  # absolute path, instead of a scenario
    plugins: str | None = None  # absolute path of a module of effects outside the registry (plugin_effects)
    digests: tuple[tuple[str, str], ...] = field(default=(), compare=False)  # file -> sha256

    @property
    def key(self) -> str:
        """sha256 (16 hex) of the definition, the named files' content and the package version."""
        d = asdict(self)
        # Files count by name and content, not by where they sit: a moved campaign keeps its results.
        d["content"] = sorted(h for _, h in d.pop("digests"))
        for f in ("scenario", "model", "recording", "plugins"):
            if d[f] and Path(d[f]).is_absolute():
                d[f] = Path(d[f]).name
        d["version"] = __version__
        text = json.dumps(d, sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def label(self) -> str:
        """A short human name: scenario or recording, case, setting, seed."""
        what = Path(self.recording).name if self.recording else Path(self.scenario or "").stem
        parts = [what, self.case if not self.recording else "", self.setting if self.setting != "default" else ""]
        seed = f"seed {self.seed}" if self.seed is not None else ""
        return " ".join(p for p in parts + [seed] if p)


@dataclass(frozen=True)
class Campaign:
    """A parsed spec: its name, file and tasks in a fixed order."""

    name: str
    run: str
    source: str
    tasks: tuple[Task, ...]


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _resolve(t: Table, key: str, value: str, base: Path, must_exist: bool = True) -> Path:
    p = Path(value).expanduser()
    p = p if p.is_absolute() else base / p
    if must_exist and not p.is_file():
        raise t.error(key, f"file not found: {p}")
    return p.resolve()


def _scenario(t: Table, value: str, base: Path) -> tuple[str, Path]:
    """A built-in scenario name (kept as the name) or a TOML path (made absolute)."""
    if not value.endswith(".toml"):
        path = builtin_path(f"scenarios/{value}.toml")
        if not path.is_file():
            raise t.error("scenarios", f"no built-in scenario {value!r} (nor a .toml path)")
        return value, path
    p = _resolve(t, "scenarios", value, base)
    return str(p), p


def _seeds(t: Table) -> list[int]:
    raw = t.raw("seeds", 1)
    if isinstance(raw, bool) or not isinstance(raw, (int, list)):
        raise t.error("seeds", f"expected a count or a list of integers, got {raw!r}")
    if isinstance(raw, int):
        if raw < 1:
            raise t.error("seeds", f"expected at least 1, got {raw}")
        first = t.int("first_seed", 1, min=0)
        return list(range(first, first + raw))
    if not raw or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
        raise t.error("seeds", f"expected a non-empty list of integers >= 0, got {raw!r}")
    return list(raw)


def plugin_effects(path: str | Path | None) -> dict[str, fx.Effect]:
    """Fresh instances of a plugin module's effects (its plugins() -> {name: Effect}); {} without one."""
    if path is None:
        return {}
    spec = importlib.util.spec_from_file_location(f"streamest_plugins_{Path(path).stem}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if not callable(getattr(mod, "plugins", None)):
        raise ValueError(f"{path}: a plugin module defines plugins() -> {{name: Effect}}")
    return dict(mod.plugins())


def expected_of(path: str | Path | None) -> dict:
    """A plugin module's EXPECTED (for scoring only: each effect's right channel and mechanism); {} without."""
    if path is None:
        return {}
    spec = importlib.util.spec_from_file_location(f"streamest_plugins_{Path(path).stem}_expected", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return dict(getattr(mod, "EXPECTED", {}))


def _cases(root: Table, plugins: dict[str, fx.Effect]) -> dict[str, tuple[str, ...]]:
    if not root.has("cases"):
        return {"clean": ()}
    ct = root.table("cases")
    out = {}
    for name in ct.data:
        specs = ct.strings(name)
        for s in specs:
            try:
                fx.parse_spec(s, plugins=plugins)
            except (KeyError, ValueError) as exc:
                raise ct.error(name, f"bad effect {s!r}: {exc}") from None
        out[name] = tuple(specs)
    if not out:
        raise root.error("cases", "no cases: give at least one (clean = [] for none)")
    return out


def _settings(root: Table, base: Path) -> dict[str, str | None]:
    if not root.has("settings"):
        return {"default": None}
    st = root.table("settings")
    out = {}
    for name in st.data:
        s = st.table(name)
        model = s.str("model", "")
        out[name] = str(_resolve(s, "model", model, base)) if model else None
        s.finish()
    if not out:
        raise root.error("settings", "no settings: give at least one (default = {} for the built-in model)")
    return out


def load(spec: str | Path) -> Campaign:
    """Read and check a campaign spec; every error names the file and key at fault."""
    spec = Path(spec)
    root = Table.load(spec)
    base = spec.resolve().parent
    for k in root.data:
        if k not in TABLES:
            raise root.error(k, f"unknown table (a spec has {', '.join(f'[{t}]' for t in TABLES)})")
    c = root.table("campaign")
    name = c.str("name", spec.stem)
    run = c.str("run", choices=RUNS)
    settings = _settings(root, base)
    tasks: list[Task] = []
    if c.has("recordings"):
        if c.has("scenarios"):
            raise c.error("recordings", "give scenarios or recordings, not both")
        if root.has("cases"):
            raise root.error("cases", "cases are effects to simulate: they apply to scenarios, not to recordings")
        paths: list[Path] = []
        for pattern in c.strings("recordings"):
            full = pattern if Path(pattern).is_absolute() else str(base / pattern)
            hits = sorted(glob.glob(full))
            if not hits and not glob.has_magic(full):
                hits = [full]  # a plain path that does not exist: the task fails and says so
            if not hits:
                raise c.error("recordings", f"{pattern!r} matches no file")
            paths += [Path(h).resolve() for h in hits]
        for p in paths:
            for sname, model in settings.items():
                digests = [(str(p), _digest(p) if p.is_file() else "missing")]
                if model:
                    digests.append((model, _digest(Path(model))))
                tasks.append(Task(run, recording=str(p), setting=sname, model=model, digests=tuple(digests)))
    else:
        scen = [_scenario(c, s, base) for s in c.strings("scenarios")]
        if not scen:
            raise c.error("scenarios", "no scenarios (or give recordings)")
        hours = c.float("hours", 0.0, min=0.0) or None
        draw = c.bool("draw_truth", False)
        ideal = c.bool("ideal", False)
        seeds = _seeds(c)
        plug = str(_resolve(c, "plugins", c.str("plugins"), base)) if c.has("plugins") else None
        try:
            plugins = plugin_effects(plug)
        except (ValueError, SyntaxError, ImportError) as exc:
            raise c.error("plugins", str(exc)) from None
        cases = _cases(root, plugins)
        for sname, spath in scen:
            for case, effects in cases.items():
                for setting, model in settings.items():
                    for seed in seeds:
                        digests = [(str(spath), _digest(spath))]
                        if model:
                            digests.append((model, _digest(Path(model))))
                        if plug:
                            digests.append((plug, _digest(Path(plug))))
                        tasks.append(Task(run, seed, sname, hours, case, effects, setting, model, draw,
                                          ideal=ideal, plugins=plug, digests=tuple(digests)))
    c.finish()
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"{spec}: the spec defines the same task twice (a repeated seed, recording or setting)")
    return Campaign(name, run, str(spec), tuple(tasks))
