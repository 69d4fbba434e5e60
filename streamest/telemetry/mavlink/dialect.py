"""The MSS MAVLink dialect: generated from mss.xml by pymavlink's mavgen at first use, then cached.

mavgen defaults to wire protocol 1.0, which silently drops message IDs above 255, so the module is
generated for 2.0 explicitly, and MAVLINK20=1 is set before mavutil is imported (mavutil picks
its wire protocol from the environment at import). The module is cached under the user's cache
folder, keyed by the XML's and pymavlink's content, and written atomically so that processes
starting together do not read a half-written file.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path
from types import ModuleType

os.environ.setdefault("MAVLINK20", "1")

XML_PATH = Path(__file__).with_name("mss.xml")
FRAME_ID, HOUSEKEEPING_ID, EVENT_ID, SOURCE_ID = 44000, 44001, 44002, 44003
MAX_ACCELS = 8  # the width of the dialect's per-accelerometer arrays


def cache_dir() -> Path:
    """Where generated modules are kept: $STREAMEST_CACHE, else $XDG_CACHE_HOME/streamest, else ~/.cache/streamest."""
    root = os.environ.get("STREAMEST_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "streamest")
    return Path(root) / "mavlink"


def _key() -> str:
    import pymavlink

    h = hashlib.sha256(XML_PATH.read_bytes())
    h.update(getattr(pymavlink, "__version__", "").encode())
    gen = Path(pymavlink.__file__).parent / "generator" / "mavgen_python.py"
    h.update(gen.read_bytes())
    return h.hexdigest()[:16]


def generate(out_py: Path) -> Path:
    """Run mavgen (Python 3, wire protocol 2.0) on mss.xml and its include into out_py."""
    import pymavlink
    from pymavlink.generator import mavgen, mavparse

    out_py.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_py.parent) as tmp:
        xml = Path(tmp) / "streamest_mss.xml"
        shutil.copy(XML_PATH, xml)
        # mavgen resolves <include> beside the XML: minimal.xml comes from the installed pymavlink.
        shutil.copy(Path(pymavlink.__file__).parent / "dialects" / "v20" / "minimal.xml", Path(tmp) / "minimal.xml")
        opts = mavgen.Opts(str(Path(tmp) / "streamest_mss"), wire_protocol=mavparse.PROTOCOL_2_0,
                           language="Python3", validate=True)
        log = io.StringIO()
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            ok = mavgen.mavgen(opts, [str(xml)])
        py = Path(tmp) / "streamest_mss.py"
        if ok is False or not py.exists():
            raise RuntimeError(f"mavgen failed on {XML_PATH}:\n{log.getvalue()[-2000:]}")
        os.replace(py, out_py)
    return out_py


@lru_cache(maxsize=1)
def module() -> ModuleType:
    """The generated dialect module (generated on first use, then loaded from the cache)."""
    py = cache_dir() / f"streamest_mss_{_key()}.py"
    if not py.exists():
        generate(py)
    spec = importlib.util.spec_from_file_location("streamest_mss", py)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ids = {FRAME_ID, HOUSEKEEPING_ID, EVENT_ID, SOURCE_ID}
    if not ids <= set(mod.mavlink_map):  # the wire-protocol-1.0 trap: IDs above 255 dropped
        raise RuntimeError(f"{py}: the generated dialect lacks message IDs {sorted(ids - set(mod.mavlink_map))}")
    return mod
