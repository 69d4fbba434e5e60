"""Validated reading of TOML tables: every error names the file, the key and what is wrong."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np


class ConfigError(ValueError):
    """A configuration file is missing a key, has a wrong value, or cannot be read."""


_MISSING = object()


class Table:
    """A TOML table with its file and key path, handing out checked values.

    Keys that are read are remembered, so `finish()` can reject unknown keys (typos).
    """

    def __init__(self, data: dict[str, Any], source: str, path: str = "") -> None:
        self.data = data
        self.source = source
        self.path = path
        self._used: set[str] = set()

    @classmethod
    def load(cls, file: str | Path) -> "Table":
        """Read a TOML file into a Table; unreadable or malformed files raise ConfigError."""
        file = Path(file)
        try:
            with open(file, "rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"{file}: file not found") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{file}: not valid TOML: {exc}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{file}: not UTF-8 text (byte {exc.start}), so not TOML") from None
        except IsADirectoryError:
            raise ConfigError(f"{file}: is a folder, not a TOML file") from None
        except OSError as exc:
            raise ConfigError(f"{file}: cannot be read ({exc.strerror or exc})") from None
        return cls(data, str(file))

    # -- helpers -----------------------------------------------------------------------------
    def key(self, name: str) -> str:
        """The dotted key path of `name` inside this table."""
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, problem: str) -> ConfigError:
        """A ConfigError naming this file and key."""
        return ConfigError(f"{self.source}: {self.key(name)}: {problem}")

    def has(self, name: str) -> bool:
        """Whether the key is present."""
        return name in self.data

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        """The value as TOML gave it; missing keys without default raise ConfigError."""
        self._used.add(name)
        if name not in self.data:
            if default is _MISSING:
                raise self.error(name, "missing key")
            return default
        return self.data[name]

    # -- typed accessors -----------------------------------------------------------------------
    def float(self, name: str, default: Any = _MISSING, *, min: float | None = None,
              max: float | None = None, positive: bool = False) -> float:
        """A real number, optionally bounded."""
        value = self.raw(name, default)
        if value is None:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not np.isfinite(value):
            raise self.error(name, f"expected a finite number, got {value}")
        if positive and value <= 0:
            raise self.error(name, f"must be > 0, got {value}")
        if min is not None and value < min:
            raise self.error(name, f"must be >= {min}, got {value}")
        if max is not None and value > max:
            raise self.error(name, f"must be <= {max}, got {value}")
        return value

    def int(self, name: str, default: Any = _MISSING, *, min: int | None = None,
            max: int | None = None) -> int:
        """An integer, optionally bounded."""
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"expected an integer, got {value!r}")
        if min is not None and value < min:
            raise self.error(name, f"must be >= {min}, got {value}")
        if max is not None and value > max:
            raise self.error(name, f"must be <= {max}, got {value}")
        return value

    def bool(self, name: str, default: Any = _MISSING) -> bool:
        """A boolean."""
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"expected true or false, got {value!r}")
        return value

    def str(self, name: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None) -> str:
        """A string, optionally one of `choices`."""
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def array(self, name: str, shape: tuple[int | None, ...], default: Any = _MISSING) -> np.ndarray:
        """A numeric array of the given shape (None: any length along that axis)."""
        value = self.raw(name, default)
        if value is None:
            return value
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise self.error(name, f"expected numbers in an array of shape {_shape_text(shape)}, "
                                   f"got {value!r}") from None
        if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
            raise self.error(name, f"wrong shape: expected {_shape_text(shape)}, got {_shape_text(arr.shape)}")
        if not np.all(np.isfinite(arr)):
            raise self.error(name, "contains a non-finite number")
        return arr

    def vector(self, name: str, n: int = 3, default: Any = _MISSING) -> np.ndarray:
        """A numeric vector of length n."""
        return self.array(name, (n,), default)

    def unit_vector(self, name: str, n: int = 3, tol: float = 1e-6) -> np.ndarray:
        """A vector whose norm is 1 within `tol`."""
        v = self.vector(name, n)
        norm = float(np.linalg.norm(v))
        if abs(norm - 1.0) > tol:
            raise self.error(name, f"not a unit vector (norm {norm:.6g}); give a direction of norm 1")
        return v

    def strings(self, name: str, default: Any = _MISSING) -> list[str]:
        """A list of strings."""
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(name, f"expected a list of strings, got {value!r}")
        return list(value)

    def table(self, name: str, default: Any = _MISSING) -> "Table":
        """A sub-table; a missing one with default={} gives an empty Table."""
        value = self.raw(name, default)
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table, got {type(value).__name__}")
        return Table(value, self.source, self.key(name))

    def tables(self, name: str, default: Any = _MISSING) -> list["Table"]:
        """An array of tables ([[name]] in TOML)."""
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, "expected an array of tables ([[...]])")
        return [Table(v, self.source, f"{self.key(name)}[{i}]") for i, v in enumerate(value)]

    def finish(self) -> None:
        """Reject keys that nothing read: they are typos or unsupported settings."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise self.error(unknown[0], "unknown key" + (
                f" (also unknown: {', '.join(unknown[1:])})" if len(unknown) > 1 else ""))


def _shape_text(shape: tuple) -> str:
    return "[" + " x ".join("N" if s is None else str(s) for s in shape) + "]"
