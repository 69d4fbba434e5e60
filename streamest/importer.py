"""CSV log -> recording: read it by the body's column map, find the free flight, write the MCAP.

The recording is the project's own format (docs/ICD.md): the body as metadata `streamest.body`,
the frames on /mss/frames (counts and rad/s), the auxiliary channels on /aux/channels, the
free-flight window as an Event of kind `free_flight` (t_ns its start, duration_s its length) and
everything the import measured (sampling, the detector's fit, the source file's sha256) as
metadata `streamest.import`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .config.body import load_body
from .config.builtin import builtin_path
from .config.tables import ConfigError
from .config.tables import Table
from .preprocess.free_flight import FreeFlight, FreeFlightError, detect_free_flight
from .telemetry.csv_import import CsvImportError, load_column_map, read_csv, triad_index
from .telemetry.frames import Event
from .telemetry.mcap_io import AUX_TOPIC, RecordingWriter

DETECTOR_KEYS = ("threshold_m_s2", "lowpass_hz", "seed_rate_rad_s", "end_guard_s", "min_duration_s")


def _detector_settings(path: Path) -> tuple[list[str] | None, dict]:
    t = Table.load(path).table("import")
    ff = t.table("free_flight", {})
    triad = ff.strings("triad") if ff.has("triad") else None
    kw = {k: ff.float(k, positive=True) for k in DETECTOR_KEYS if ff.has(k)}
    ff.finish()
    return triad, kw


def body_file(body: str | Path) -> Path:
    """A body TOML path, or a built-in body by name ('tumbling_body' is config/tumbling_body.toml)."""
    p = Path(body)
    if p.is_file():
        return p
    if not p.suffix and builtin_path(f"{p.name}.toml").is_file():
        return builtin_path(f"{p.name}.toml")
    raise ConfigError(f"{p}: body file not found (give a TOML path or a built-in name such as tumbling_body)")


def import_csv(log: str | Path, body: str | Path, output: str | Path, *,
               window_s: tuple[float, float] | None = None, column_map: str | Path | None = None) -> dict:
    """Import a CSV IMU log as a recording; the free-flight window is detected unless window_s is given.

    `body` is a body TOML with an `[import.csv]` column map (or give `column_map`, a TOML holding
    that table) and optionally `[import.free_flight]` detector settings; `window_s` = (start, end)
    in seconds from the log's first row. Returns what `streamest.import` metadata records.
    """
    body_path = body_file(body)
    b = load_body(body_path)
    map_path = Path(column_map) if column_map is not None else body_path
    cmap = load_column_map(map_path, b)
    log = read_csv(log, b, cmap)
    if window_s is not None:
        start, end = (float(v) for v in window_s)
        if not (log.t_s[0] <= start < end <= log.t_s[-1] + 1e-9):
            raise CsvImportError(f"{log.info['source_file']}: window {start}:{end} s is not inside the log "
                                 f"(0 to {log.t_s[-1]:.6f} s)")
        flight = {"start_s": start, "end_s": end, "duration_s": end - start, "source": "given (window_s)"}
    else:
        triad, kw = _detector_settings(map_path)
        if triad is None:
            raise CsvImportError(f"{map_path}: no [import.free_flight] triad to detect the free flight "
                                 "with; name three accelerometers at one point, or give the window")
        idx = triad_index(b, triad)
        signs = np.sign(b.stack("direction")[idx].sum(axis=1))
        try:
            ff: FreeFlight = detect_free_flight(log.t_s, log.gyro_rad_s @ b.gyro.axes,
                                                log.accel_m_s2[:, idx] * signs, **kw)
        except FreeFlightError as exc:
            raise CsvImportError(f"{log.info['source_file']}: {exc}; give the window instead") from None
        flight = {**ff.to_dict(), "source": "detected", "settings": kw, "triad": triad}
    log.info["free_flight"] = flight
    # The recording's body samples at the log's own rate (the body file's is its nominal prior).
    b = dataclasses.replace(b, sample_rate_hz=float(log.info["sample_rate_hz"]))
    start_ns = int(round(flight["start_s"] * 1e9))
    event = Event(start_ns, "free_flight", "free_flight", flight["end_s"] - flight["start_s"],
                  text=f"{flight['source']}: {flight['start_s']:.6f} to {flight['end_s']:.6f} s")
    with RecordingWriter(output, packet_s=b.packet_s, flush_interval_s=float("inf"), atomic=True) as w:
        w.add_metadata("streamest.body", b.to_dict())
        w.add_metadata("streamest.import", log.info)
        streams = {"/mss/frames": log.frames}
        if len(log.aux.accel_names):
            streams[AUX_TOPIC] = log.aux
        w.write_span(streams, [event])
    return {**log.info, "output": str(output)}
