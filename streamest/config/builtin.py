"""Where the built-in configuration files are, installed or in a source checkout."""

from __future__ import annotations

from pathlib import Path

from .tables import ConfigError


def config_dir() -> Path:
    """The folder holding the built-in TOML files (the repository's config/)."""
    package = Path(__file__).resolve().parents[1]
    # Installed: the wheel carries config/ as streamest/builtin_config/ (see pyproject.toml).
    # Source checkouts and editable installs: config/ beside the package.
    for root in (package / "builtin_config", package.parent / "config"):
        if (root / "sloshsat.toml").is_file():
            return root
    raise ConfigError(f"built-in configuration not found (expected sloshsat.toml in {package / 'builtin_config'} "
                      f"or {package.parent / 'config'}); reinstall streamest")


def builtin_path(name: str) -> Path:
    """The path of a built-in file, e.g. 'sloshsat.toml' or 'scenarios/pass.toml'."""
    return config_dir() / name


def scenario_names() -> list[str]:
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in (config_dir() / "scenarios").glob("*.toml"))


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A scenario file from a built-in name ('pass') or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"{p}: scenario file not found")
        return p
    candidate = config_dir() / "scenarios" / f"{name_or_path}.toml"
    if not candidate.is_file():
        raise ConfigError(f"unknown scenario {str(name_or_path)!r}; built-in scenarios: "
                          f"{', '.join(scenario_names())}, or give a path to a .toml file")
    return candidate
