"""The decoders under fuzzing, their seed inputs and a byte mutator: shared by tests/test_fuzz.py
(hypothesis, a bounded number of cases in CI) and benchmarks/fuzz_decoders.py (the long run).

Each target takes bytes and returns "accepted" or "refused" (the decoder's own error, one line,
naming a file). Anything else is a crash: an exception of another type propagates, and an
expected type whose message is not one line naming a file raises Unclear.
"""

from __future__ import annotations

import atexit
import os
import re
import shutil
import tempfile
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

from streamest.config.builtin import builtin_path
from streamest.config.tables import ConfigError
from streamest.telemetry.csv_import import CsvImportError
from streamest.telemetry.mcap_io import RecordingError

ROOT = Path(__file__).resolve().parents[1]
SCRATCH = Path(os.environ.get("STREAMEST_FUZZ_DIR", "/dev/shm" if Path("/dev/shm").is_dir() else tempfile.gettempdir()))


class Unclear(Exception):
    """An expected error type whose message does not say which file (or packet) is at fault."""


def _scratch(name: str) -> Path:
    d = SCRATCH / f"streamest-fuzz-{os.getpid()}"
    if not d.is_dir():
        d.mkdir(parents=True, exist_ok=True)
        atexit.register(shutil.rmtree, d, True)
    return d / name


_FILE = re.compile(r"\S*/\S+|\S+\.(toml|mcap|csv|gz)\b")  # a path, or a file's name


def _refused(exc: Exception) -> str:
    """"refused" for a clear one-line error naming a file; Unclear otherwise."""
    text = str(exc)
    if "\n" in text or not _FILE.search(text):
        raise Unclear(f"{type(exc).__name__} not one line naming a file: {text[:200]}") from exc
    return "refused"


# ---------------------------------------------------------------------------------------------
# MCAP recordings
# ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=None)
def mcap_seeds() -> tuple[bytes, ...]:
    """Two small recordings (zstd and plain chunks, several chunks each) of 3 s of a simulated pass."""
    from streamest.config.body import load_body
    from streamest.telemetry.frames import Event, Series
    from streamest.telemetry.mcap_io import RecordingWriter

    body = load_body(None)
    rng = np.random.default_rng(0)
    n, m = 90, body.n_accel
    t = (np.arange(n) * (1e9 / 30)).astype(np.int64)
    names = tuple(body.accel_names)
    frames = Series("MssFrames", {"t_ns": t, "counter": np.arange(n, dtype=np.uint32),
                                  "accel_counts": rng.integers(-2000, 2000, (n, m)).astype(np.int32),
                                  "gyro_rad_s": rng.normal(0, 0.3, (n, 3)).astype(np.float32)}, names)
    th = t[::10]
    k = len(th)
    hk = Series("Housekeeping", {"t_ns": th, "accel_temperature_degC": np.full((k, m), 20.0, np.float32),
                                 "box_temperature_degC": np.full(k, 21.0, np.float32),
                                 "hpt_bar": np.full(k, 150.0, np.float32),
                                 "bus_voltage_V": np.full(k, 28.0, np.float32)}, names)
    out = []
    for compress in (True, False):
        p = _scratch(f"seed_{compress}.mcap")
        with RecordingWriter(p, chunk_size=2048, compress=compress, flush_interval_s=float("inf")) as w:
            w.add_metadata("streamest.body", body.to_dict())
            w.write_span({"/mss/frames": frames, "/mss/housekeeping": hk}, [Event(int(t[5]), "mss_on", "mss_on")])
        out.append(p.read_bytes())
        p.unlink()
    return tuple(out)


def mcap_target(data: bytes) -> str:
    """Open, read and summarise a recording made of `data`."""
    from streamest.telemetry.info import info
    from streamest.telemetry.mcap_io import Recording

    p = _scratch("case.mcap")
    p.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            rec = Recording(p)
            rec.read()
            rec.read_truth()
            info(p)
            if rec.metadata("streamest.body") is not None:
                rec.body()
        except (RecordingError, ConfigError) as exc:
            return _refused(exc)
    return "accepted"


# ---------------------------------------------------------------------------------------------
# MAVLink
# ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=None)
def mavlink_seeds() -> tuple[bytes, ...]:
    """A stream of every MSS packet kind (frames, housekeeping, an event, source, heartbeat), plain and signed."""
    from streamest.config.body import load_body
    from streamest.telemetry.frames import Event, FrameView, HousekeepingView
    from streamest.telemetry.mavlink import codec
    from streamest.telemetry.mavlink.link import parser

    body = load_body(None)
    m = body.n_accel
    out = []
    for key in (None, bytes(range(32))):
        mav = parser(key=key, sign_outgoing=key is not None)
        pk = [codec.heartbeat_message(mav), codec.source_message(mav, body.to_dict(), body.accel_names, 3)]
        for i in range(3):
            pk.append(codec.encode_record(mav, FrameView(i * 33_333_333, i, np.arange(m, dtype=np.int32) * 7 - 20,
                                                         np.array([0.01, 0.3, -0.02], np.float32))))
        pk.append(codec.encode_record(mav, HousekeepingView(0, np.full(m, 20.0, np.float32), np.float32(21.0),
                                                            np.float32(150.0), np.float32(28.0))))
        pk.append(codec.encode_record(mav, Event(5, "thruster", "T1", 0.2, 1.0, "a firing")))
        out.append(b"".join(pk))
    return tuple(out)


def mavlink_target(data: bytes, cut: int = 0) -> str:
    """Parse `data` as a stream (cut into two reads at `cut`) and as one datagram; decode what parses."""
    from streamest.telemetry.mavlink import codec
    from streamest.telemetry.mavlink.link import parse, parser

    for key in (None, bytes(range(32))):
        mav = parser(key=key)
        cut = min(max(cut, 0), len(data))
        msgs = []
        for part in (data[:cut], data[cut:]):
            got, _left = parse(mav, part, datagram=False)
            msgs += got
        codec.decode_messages(msgs, 6)
        got, _left = parse(parser(key=key), data, datagram=True)
        codec.decode_messages(got, 6)
    return "accepted"  # a link never refuses a stream: bad packets are counted, not raised


# ---------------------------------------------------------------------------------------------
# CSV IMU logs
# ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=None)
def csv_seeds() -> tuple[bytes, ...]:
    """A 60-row log in the tumbling-body dataset's columns (plain, and the same gzip-compressed)."""
    import gzip

    lsb = 0.0047900390625
    rng = np.random.default_rng(1)
    lines = ["time_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,flywheel_rad_s,time_us"]
    for i in range(60):
        a = rng.integers(-1700, 1700, 3) * lsb
        g = rng.normal(0, 1, 3)
        lines.append(f"{i * 248e-6:.6f},{g[0]:.7f},{g[1]:.7f},{g[2]:.7f},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},"
                     f"{100.0 + i:.5f},{66114320 + 248 * i}")
    text = ("\n".join(lines) + "\n").encode()
    return text, gzip.compress(text, mtime=0)


@lru_cache(maxsize=1)
def _tumbling():
    from streamest.config.body import load_body
    from streamest.telemetry.csv_import import load_column_map

    path = builtin_path("tumbling_body.toml")
    body = load_body(path)
    return body, load_column_map(path, body)


def csv_target(data: bytes) -> str:
    """Read `data` as a CSV log by the tumbling body's column map."""
    from streamest.telemetry.csv_import import read_csv

    body, cmap = _tumbling()
    p = _scratch("case.csv")
    p.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            read_csv(p, body, cmap)
        except CsvImportError as exc:
            return _refused(exc)
    return "accepted"


# ---------------------------------------------------------------------------------------------
# TOML configuration
# ---------------------------------------------------------------------------------------------
TOML_FILES = ("sloshsat.toml", "sloshsat_sim.toml", "filter.toml", "monitor.toml", "scenarios/pass.toml",
              "tumbling_body.toml")
TOML_LOADER = (0, 1, 2, 3, 4, 0, 5)  # each seed's loader in toml_target (the campaign spec last)


@lru_cache(maxsize=None)
def toml_seeds() -> tuple[bytes, ...]:
    """The built-in configuration files, and a campaign spec."""
    spec = b'[campaign]\nname = "c"\nrun = "replay"\nscenarios = ["steady"]\nhours = 0.1\nseeds = 2\n' \
           b'[cases]\nclean = []\ntilt = ["accel_misalignment:Y1=2e-3"]\n'
    return tuple(builtin_path(f).read_bytes() for f in TOML_FILES) + (spec,)


def toml_target(data: bytes, which: int = 0) -> str:
    """Load `data` with each of the TOML loaders (body, world, model, monitor settings, scenario, campaign)."""
    from streamest.workflows.campaigns.spec import load as load_campaign
    from streamest.config.body import load_body
    from streamest.spec.model_file import load_model
    from streamest.live.settings import load_settings
    from streamest.sim.scenario import load_scenario
    from streamest.sim.world import load_world

    p = _scratch("case.toml")
    p.write_bytes(data)
    loaders = (load_body, lambda f: load_world(f), lambda f: load_model(load_body(None), f), load_settings,
               load_scenario, load_campaign)
    try:
        loaders[which % len(loaders)](p)
    except ConfigError as exc:
        return _refused(exc)
    return "accepted"


# ---------------------------------------------------------------------------------------------
# mutation
# ---------------------------------------------------------------------------------------------
def mutate(data: bytes, rng: np.random.Generator, dictionary: tuple[bytes, ...] = ()) -> bytes:
    """A few random edits: flip, set, insert or delete bytes, cut, splice a chunk, or insert a token."""
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(0, 8))
        n = len(b)
        i = int(rng.integers(0, n + 1)) if n else 0
        if op == 0 and n:
            b[min(i, n - 1)] ^= 1 << int(rng.integers(0, 8))
        elif op == 1 and n:
            b[min(i, n - 1)] = int(rng.choice([0, 1, 0x7F, 0x80, 0xFF, int(rng.integers(0, 256))]))
        elif op == 2:
            b[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8))
        elif op == 3 and n:
            del b[i:i + int(rng.integers(1, 17))]
        elif op == 4 and n:
            b = b[:i]
        elif op == 5 and n > 8:
            j = int(rng.integers(0, n))
            k = int(rng.integers(1, 64))
            b[i:i] = b[j:j + k]
        elif op == 6 and n >= 8:  # a length or count field set to something extreme
            v = int(rng.choice([0, 1, 0xFFFFFFFF, 0x7FFFFFFF, 1 << 40, int(rng.integers(0, 1 << 16))]))
            k = int(rng.choice([1, 2, 4, 8]))
            j = min(i, n - k)
            b[j:j + k] = (v & ((1 << (8 * k)) - 1)).to_bytes(k, "little")
        elif op == 7 and dictionary:
            b[i:i] = dictionary[int(rng.integers(0, len(dictionary)))]
    return bytes(b)


TOML_TOKENS = (b"nan", b"inf", b"-inf", b"-1", b"0", b"1e308", b"[]", b"{}", b'""', b"true", b"[[x]]\n", b"\n[",
               b"=", b"\"", b",", b"1e-300", b"[1, 2]", b"[[1, 2], [3]]")
CSV_TOKENS = (b",", b"\n", b"nan", b"inf", b"-", b"1e309", b"\r\n", b"\"", b"\x00", b"time_us", b",,", b"1e-9")

TARGETS = {
    "mcap": (mcap_target, mcap_seeds, ()),
    "mavlink": (mavlink_target, mavlink_seeds, ()),
    "csv": (csv_target, csv_seeds, CSV_TOKENS),
    "toml": (toml_target, toml_seeds, TOML_TOKENS),
}
