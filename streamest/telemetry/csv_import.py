"""Reading IMU logs in CSV into the recording's streams, by a column map the body file carries.

The map is the body file's `[import.csv]` table (or a separate TOML with the same table): which
column is the time and in what unit, which column feeds each accelerometer and gyro the body
names, and which columns are auxiliary channels (a flywheel's speed). A 3-axis accelerometer is
three single-axis entries of the body at one point. Accelerometer values are stored as the counts
the recording holds (`value / counts_to_m_s2`); a column that is not on that grid is refused,
since rounding it would lose what was measured. This module knows no physics: finding the
free-flight window is `preprocess/free_flight.py`'s, and `streamest.import_csv` joins the two.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config.body import Body
from ..config.tables import ConfigError, Table
from .frames import Series

TIME_UNITS_NS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
ACCEL_UNITS_M_S2 = {"m/s^2": 1.0, "g": 9.80665, "counts": None}
GYRO_UNITS_RAD_S = {"rad/s": 1.0, "deg/s": np.pi / 180.0}
GRID_TOLERANCE_COUNTS = 0.02  # printed decimals leave ~1e-4 count; more than this is not a count grid


class CsvImportError(ValueError):
    """A CSV log cannot be imported (the message names the file, line or column at fault)."""


@dataclass(frozen=True)
class ColumnMap:
    """Which CSV column feeds which channel of the body, and in what unit."""

    time_column: str
    time_unit: str
    accelerometer_unit: str
    gyro_unit: str
    columns: dict[str, str]  # body channel (accelerometer or gyro name) -> CSV column
    aux: dict[str, str] = field(default_factory=dict)  # aux channel name (with unit) -> CSV column
    delimiter: str = ","
    source: str = ""


def load_column_map(path: str | Path, body: Body) -> ColumnMap:
    """The `[import.csv]` table of a body (or import) TOML file, checked against the body's channels."""
    root = Table.load(path)
    t = root.table("import").table("csv")
    cols = t.table("columns")
    wanted = list(body.accel_names) + list(body.gyro.names)
    columns = {}
    for name in wanted:
        if not cols.has(name):
            raise cols.error(name, f"no column given for the body's channel {name!r} "
                                   f"(the body has {', '.join(wanted)})")
        columns[name] = cols.str(name)
    extra = sorted(set(cols.data) - set(wanted))
    if extra:
        raise cols.error(extra[0], f"{extra[0]!r} is not a channel of the body ({', '.join(wanted)})")
    aux_t = t.table("aux", {})
    aux = {k: aux_t.str(k) for k in list(aux_t.data)}
    cm = ColumnMap(t.str("time_column"), t.str("time_unit", choices=tuple(TIME_UNITS_NS)),
                   t.str("accelerometer_unit", "m/s^2", choices=tuple(ACCEL_UNITS_M_S2)),
                   t.str("gyro_unit", "rad/s", choices=tuple(GYRO_UNITS_RAD_S)),
                   columns, aux, t.str("delimiter", ","), root.source)
    aux_t.finish()
    cols.finish()
    t.finish()
    return cm


@dataclass
class ImportedLog:
    """A CSV log as the recording's streams, with what the import found out about it."""

    frames: Series
    aux: Series
    t_s: np.ndarray  # sample times from the first row, s
    accel_m_s2: np.ndarray  # (N, M) the accelerometers in m/s^2, body order
    gyro_rad_s: np.ndarray  # (N, 3)
    info: dict  # source, sha256, rows, sampling statistics


RATE_WARN = 0.02  # a log's rate this far from the body's is imported at its own rate, with a warning
RATE_REFUSE = 2.0  # and this factor apart is refused (a wrong time_unit or body)


class CsvRateWarning(UserWarning):
    """A log's sample rate differs from the body's nominal one (the log's own rate is used)."""


class CsvRecoveryWarning(UserWarning):
    """A log cut off mid-write (its last line, or its gzip stream): the complete rows before the cut were kept."""


def _decompress(raw: bytes) -> tuple[bytes, bool]:
    """The bytes of a plain or gzip log, and whether a gzip stream was cut (then its readable start)."""
    if raw[:2] != b"\x1f\x8b":
        return raw, False
    try:
        return gzip.decompress(raw), False
    except EOFError:  # a logger killed mid-write: what the stream holds up to the cut
        d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        return d.decompress(raw), True


def _open_text(path: Path) -> tuple[bytes, io.StringIO, bool]:
    raw = path.read_bytes()
    data, cut = _decompress(raw)
    if cut:  # the last line of a cut stream is never known to be whole
        data = data[:data.rfind(b"\n") + 1]
    return raw, io.StringIO(data.decode("utf-8", errors="strict")), cut


def _whole(line: str, idx: list[int], n_fields: int, delimiter: str) -> bool:
    """Whether a line has every field and the used ones are numbers (a line cut mid-write does not)."""
    cells = line.rstrip("\r\n").split(delimiter)
    if len(cells) < n_fields:
        return False
    try:
        [float(cells[i]) for i in idx]
    except ValueError:
        return False
    return True


def _drop_cut_line(path: Path, fh: io.StringIO, idx: list[int], n_fields: int, delimiter: str,
                   stream_cut: bool) -> io.StringIO:
    """Without its last line when that line has no newline and is not whole: a logger stopped mid-write."""
    text = fh.getvalue()
    body_at = fh.tell()
    head, sep, last = text[body_at:].rpartition("\n")
    rows = (head.count("\n") + 1 if sep else 0)
    if last and not _whole(last, idx, n_fields, delimiter) and rows:
        warnings.warn(f"{path}: the last line (line {rows + 2}) is cut off mid-write; kept the {rows} complete "
                      "rows before it", CsvRecoveryWarning, stacklevel=4)
        out = io.StringIO(text[:body_at] + head + sep)
        out.seek(body_at)
        return out
    if stream_cut:
        warnings.warn(f"{path}: the gzip stream is cut off; kept the {rows + bool(last)} complete rows before the cut",
                      CsvRecoveryWarning, stacklevel=4)
    return fh


def _read_columns(path: Path, names: list[str], delimiter: str) -> tuple[dict[str, np.ndarray], str, int]:
    try:
        raw, fh, stream_cut = _open_text(path)
    except (OSError, UnicodeDecodeError, EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise CsvImportError(f"{path}: cannot be read as a (gzip) UTF-8 CSV: {exc}") from None
    header = [h.strip() for h in fh.readline().rstrip("\r\n").split(delimiter)]
    missing = [n for n in names if n not in header]
    if missing:
        raise CsvImportError(f"{path}: no column {missing[0]!r} in the header "
                           f"(it has {', '.join(header)}); fix the column map")
    idx = [header.index(n) for n in names]
    fh = _drop_cut_line(path, fh, idx, len(header), delimiter, stream_cut)
    body_at = fh.tell()
    try:
        data = np.loadtxt(fh, delimiter=delimiter, usecols=idx, dtype=float, ndmin=2)
    except ValueError as exc:
        fh.seek(body_at)
        raise CsvImportError(f"{path}: {_first_bad_cell(fh, idx, header, delimiter) or exc}") from None
    if not len(data):
        raise CsvImportError(f"{path}: no data rows after the header")
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise CsvImportError(f"{path}: line {r + 2}, column {names[c]!r}: not a finite number ({data[r, c]})")
    return {n: data[:, i] for i, n in enumerate(names)}, hashlib.sha256(raw).hexdigest(), len(data)


def _first_bad_cell(fh, idx: list[int], header: list[str], delimiter: str) -> str:
    """Where the first unreadable cell is (numpy's own row numbers are not consistent)."""
    for line_no, line in enumerate(fh, start=2):
        cells = line.rstrip("\r\n").split(delimiter)
        if len(cells) < len(header):
            return f"line {line_no}: {len(cells)} fields, the header has {len(header)}"
        for i in idx:
            try:
                float(cells[i])
            except ValueError:
                return f"line {line_no}, column {header[i]!r}: {cells[i]!r} is not a number"
    return ""


def read_csv(path: str | Path, body: Body, cmap: ColumnMap) -> ImportedLog:
    """Read a CSV log by its column map into frames (counts, rad/s) and auxiliary channels."""
    path = Path(path)
    wanted = [cmap.time_column] + [cmap.columns[n] for n in body.accel_names + body.gyro.names] + list(cmap.aux.values())
    cols, sha, n = _read_columns(path, list(dict.fromkeys(wanted)), cmap.delimiter)
    t_raw = cols[cmap.time_column]
    step = np.diff(t_raw)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0])
        raise CsvImportError(f"{path}: line {i + 3}, column {cmap.time_column!r}: time does not increase "
                           f"({t_raw[i]} then {t_raw[i + 1]})")
    t_ns = np.round((t_raw - t_raw[0]) * TIME_UNITS_NS[cmap.time_unit]).astype(np.int64)
    dt_s = np.diff(t_ns) * 1e-9
    # The timestamps decide the rate; the body's is a prior: a log more than RATE_WARN apart is
    # imported at its own rate with a warning, one a factor RATE_REFUSE apart is a unit error.
    rate_hz = body.sample_rate_hz
    if n > 1:  # the mean interval, dropped frames (gaps over 1.5 median intervals) left out
        rate_hz = 1.0 / float(np.mean(dt_s[dt_s <= 1.5 * np.median(dt_s)]))
    ratio = rate_hz / body.sample_rate_hz
    if not 1.0 / RATE_REFUSE <= ratio <= RATE_REFUSE:
        raise CsvImportError(f"{path}: samples come at {rate_hz:.1f} Hz, the body's mss.sample_rate_hz is "
                             f"{body.sample_rate_hz} (a factor {max(ratio, 1 / ratio):.1f} apart): wrong time_unit or body?")
    if abs(ratio - 1.0) > RATE_WARN:
        warnings.warn(f"{path}: samples come at {rate_hz:.1f} Hz, {100 * (ratio - 1):+.1f} % from the body's "
                      f"{body.sample_rate_hz} Hz; imported at the log's own rate", CsvRateWarning, stacklevel=2)
    counts = np.empty((n, body.n_accel), dtype=np.int32)
    accel = np.empty((n, body.n_accel))
    to_m_s2 = ACCEL_UNITS_M_S2[cmap.accelerometer_unit]
    for j, a in enumerate(body.accelerometers):
        col = cols[cmap.columns[a.name]]
        c = col if to_m_s2 is None else col * to_m_s2 / a.counts_to_m_s2
        off = np.abs(c - np.round(c))
        if off.max() > GRID_TOLERANCE_COUNTS:
            i = int(np.argmax(off))
            raise CsvImportError(f"{path}: line {i + 2}, column {cmap.columns[a.name]!r}: {col[i]} is "
                               f"{off[i]:.3f} counts off the grid of {a.name}'s counts_to_m_s2 "
                               f"{a.counts_to_m_s2} ({body.source}); rounding would lose data, so give "
                               "the sensor's true resolution")
        counts[:, j] = np.round(c).astype(np.int32)
        accel[:, j] = counts[:, j] * a.counts_to_m_s2
    gyro = np.column_stack([cols[cmap.columns[g]] * GYRO_UNITS_RAD_S[cmap.gyro_unit] for g in body.gyro.names])
    frames = Series("MssFrames", {"t_ns": t_ns, "counter": np.arange(n, dtype=np.uint32),
                                  "accel_counts": counts, "gyro_rad_s": gyro.astype(np.float32)},
                    body.accel_names)
    aux = Series("Auxiliary", {"t_ns": t_ns, "value": np.column_stack(
        [cols[c] for c in cmap.aux.values()]).astype(np.float32) if cmap.aux else np.zeros((n, 0), np.float32)},
        tuple(cmap.aux))
    gaps = int(np.sum(dt_s > 1.5 / rate_hz))
    info = {"source_file": path.name, "sha256": sha, "rows": n, "column_map": cmap.source,
            "columns": dict(cmap.columns), "aux": dict(cmap.aux), "sample_rate_hz": rate_hz,
            "body_sample_rate_hz": body.sample_rate_hz,
            "dt_s_min": float(dt_s.min()) if n > 1 else 0.0, "dt_s_max": float(dt_s.max()) if n > 1 else 0.0,
            "dt_s_median": float(np.median(dt_s)) if n > 1 else 0.0, "dt_s_std": float(dt_s.std()) if n > 1 else 0.0,
            "gaps": gaps, "first_row_time": float(t_raw[0]), "time_unit": cmap.time_unit}
    return ImportedLog(frames, aux, t_ns * 1e-9, accel, gyro, info)


def triad_index(body: Body, names: list[str]) -> list[int]:
    """Indices of three accelerometers that form an orthogonal triad at one point, in x, y, z order."""
    idx = [body.accel_index(n) for n in names]
    if len(idx) != 3:
        raise ConfigError(f"{body.source}: import.free_flight.triad needs three accelerometers, got {names}")
    pos = body.stack("position_m")[idx]
    S = body.stack("direction")[idx]
    if np.ptp(pos, axis=0).max() > 1e-6:
        raise ConfigError(f"{body.source}: the triad {names} is not at one point")
    if not np.allclose(np.abs(S), np.eye(3), atol=1e-9):
        raise ConfigError(f"{body.source}: the triad {names} must point along +-x, +-y, +-z in that order")
    return idx
