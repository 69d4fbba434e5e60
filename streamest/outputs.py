"""Outputs checked before any work, and written so that a failure never loses or truncates data.

Every writing command goes through here: `check_file` / `check_dir` refuse, before anything is
computed, an output that is one of the inputs, an existing file (unless `force`), a folder given
for a file or a file for a folder, a place that cannot be written, and a target another process
is writing (each check claims its target: an exclusive lock held until the output is complete).
`replacing` writes a file beside its target under a name unique to the process and moves it into
place only when it is complete, so a crash, a kill or a second writer leaves whatever was there
before. `write_report` writes the results' JSON first and renders the pages and
figures after it: a rendering that fails is a warning, and the JSON is already on disk.
"""

from __future__ import annotations

import atexit
import fcntl
import functools
import json
import math
import os
import shutil
import tempfile
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Iterator


class OutputError(ValueError):
    """An output path that cannot or must not be written (the message names it and why)."""


class RenderWarning(UserWarning):
    """A report page or figure could not be rendered; the results' JSON was written before it."""


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _probe_writable(folder: Path, what: str) -> None:
    """Create and remove a file in `folder`: the one test that also holds for root and read-only mounts."""
    try:
        fd, name = tempfile.mkstemp(prefix=".streamest-probe-", dir=folder)
    except OSError as exc:
        raise OutputError(f"{what}: cannot write in {folder} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(name)


_CLAIMS: dict[Path, int] = {}  # target (absolute) -> the descriptor holding its lock file
_PARTIALS: set[Path] = set()  # files this process is writing beside their targets (removed at SIGTERM)


def track_partial(path: Path) -> None:
    """Note a partial file this process writes, for abandon_all."""
    _PARTIALS.add(Path(os.path.abspath(path)))


def untrack_partial(path: Path) -> None:
    """The partial file was moved into place or removed."""
    _PARTIALS.discard(Path(os.path.abspath(path)))


def abandon_all() -> None:
    """Remove every partial file this process is writing and release its claims (on SIGTERM, before exiting)."""
    for p in list(_PARTIALS):
        try:
            p.unlink(missing_ok=True)
        except OSError:
            pass
    _PARTIALS.clear()
    _release_all()


def lock_path(path: str | Path) -> Path:
    """The lock file of an output: .NAME.lock beside it (a folder's beside the folder)."""
    p = Path(os.path.abspath(path))
    return p.with_name(f".{p.name}.lock")


def claim(path: str | Path, *, option: str = "-o") -> None:
    """Hold an exclusive lock on the output `path` for this process; refuse a target another process holds."""
    key = Path(os.path.abspath(path))
    if key in _CLAIMS:
        return
    lp = lock_path(key)
    while True:
        try:
            fd = os.open(lp, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(f"{option} {path}: cannot create its lock file {lp.name} "
                              f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise OutputError(f"{option} {path}: another process (pid {holder}) is writing it; wait for it to "
                              "finish, or choose another name") from None
        try:  # its last holder may have removed the lock file between our open and our lock
            if os.stat(lp).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _CLAIMS[key] = fd


def release(path: str | Path) -> None:
    """Give up this process's lock on the output `path` (nothing if it holds none)."""
    key = Path(os.path.abspath(path))
    fd = _CLAIMS.pop(key, None)
    if fd is not None:
        lock_path(key).unlink(missing_ok=True)  # removed while still locked: the next claimant checks the inode
        os.close(fd)


@atexit.register
def _release_all() -> None:
    for key in list(_CLAIMS):
        release(key)


def _forget_claims_in_child() -> None:
    """A forked child (a campaign's worker) closes its copies of the lock descriptors: a flock is held
    while any copy is open, so a worker that outlives a killed parent would hold the parent's claim."""
    for fd in _CLAIMS.values():
        try:
            os.close(fd)
        except OSError:
            pass
    _CLAIMS.clear()


os.register_at_fork(after_in_child=_forget_claims_in_child)


def releasing(fn: Callable) -> Callable:
    """Decorate an API function so that the outputs it claimed are released when it returns or raises
    (a long-lived process, a notebook or a test, must not keep a claim on a finished output)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        before = set(_CLAIMS)
        try:
            return fn(*args, **kwargs)
        finally:
            for key in set(_CLAIMS) - before:
                release(key)
    return wrapper


def check_file(path: str | Path, *, inputs: Iterable[str | Path] = (), force: bool = False,
               option: str = "-o") -> Path:
    """Refuse, before any work, an output file that is an input, exists (unless force), is a folder or is unwritable."""
    p = Path(path)
    what = f"{option} {p}"
    if p.is_dir():
        raise OutputError(f"{what}: is a folder; give a file name, e.g. {p / 'out.mcap'}")
    for inp in inputs:
        if p.exists() and _same_file(p, Path(inp)):
            raise OutputError(f"{what}: is the input {inp}; writing it would destroy the input, choose another name")
    if p.exists() and not force:
        raise OutputError(f"{what}: exists; pass --force to replace it, or choose another name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{what}: the folder {parent} does not exist")
    _probe_writable(parent, what)
    claim(p, option=option)
    return p


def check_dir(path: str | Path, *, owned: Iterable[str] = (), inputs: Iterable[str | Path] = (),
              force: bool = False, option: str = "-o") -> Path:
    """Check the output folder before any work: refuse a file, an unwritable place, or earlier results (unless force)."""
    p = Path(path)
    what = f"{option} {p}"
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what}: is a file, not a folder; give a folder for the report")
    for inp in inputs:
        if _same_file(p, Path(inp)):
            raise OutputError(f"{what}: is the input {inp}")
    if not force:
        earlier = [name for name in owned if (p / name).exists()]
        if earlier:
            raise OutputError(f"{what}: already holds {earlier[0]} from an earlier run; pass --force to replace "
                              "it, or choose another folder")
        for inp in inputs:
            for name in owned:
                if _same_file(p / name, Path(inp)):
                    raise OutputError(f"{what}: would overwrite the input {inp}")
    # Probe the folder, or the nearest one above it that exists, without creating anything yet:
    # a command that then fails leaves no empty folder behind.
    anc = p
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"{what}: cannot create the folder ({anc} is a file)")
    _probe_writable(anc, what)
    claim(p, option=option)
    return p


def check_space(path: str | Path, needed_bytes: int, *, option: str = "-o") -> None:
    """Refuse, before any work, an output that would not fit in its file system (with 10 % to spare)."""
    p = Path(os.path.abspath(path))
    try:
        free = shutil.disk_usage(p.parent).free
    except OSError:
        return  # a place that does not say; the writer's own error names it if it fills
    if needed_bytes * 1.1 > free:
        raise OutputError(f"{option} {path}: needs about {needed_bytes / 1e6:,.0f} MB and {p.parent} has "
                          f"{free / 1e6:,.0f} MB free; free some space, choose another place, or ask for fewer --hours")


def partial_path(path: str | Path) -> Path:
    """Where this process writes a file until it is complete: beside it, as NAME.partial-PID.SUFFIX."""
    p = Path(path)
    return p.with_name(f"{p.stem}.partial-{os.getpid()}{p.suffix}")


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a path beside `path` to write; move it into place on success, remove it on failure."""
    target = Path(path)
    tmp = partial_path(target)
    track_partial(tmp)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        untrack_partial(tmp)
        release(target)
        raise
    os.replace(tmp, target)
    untrack_partial(tmp)
    release(target)


def write_json(path: Path, data: dict) -> None:
    """Strict JSON (NaN is not JSON; json_safe has made it null), written beside and moved into place."""
    with replacing(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, allow_nan=False))


def write_report(out_dir: Path, result: dict, json_name: str, pages: dict[str, Callable[[dict], str]],
                 figures: Callable[[], list[str]] | None = None) -> dict:
    """The results' JSON first, then figures and pages; a failed rendering warns and is listed, never fatal."""
    out = Path(out_dir)
    result["outputs"] = {"json": str(out / json_name), "report": str(out / next(iter(pages))), "figures": []}
    write_json(out / json_name, result)
    failed: list[str] = []
    if figures is not None:
        try:
            result["outputs"]["figures"] = list(figures())
        except Exception as exc:  # a figure must never cost the results
            failed.append(f"figures: {type(exc).__name__}: {exc}")
    for name, render in pages.items():
        try:
            text = render(result)
        except (TypeError, ValueError):  # a null (undetermined) number the page formats: render it as a dash
            try:
                text = render(undetermined_as_dash(result))
            except Exception as exc:
                failed.append(f"{name}: {type(exc).__name__}: {exc}")
                continue
        except Exception as exc:
            failed.append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        try:
            (out / name).write_text(text)
        except OSError as exc:
            failed.append(f"{name}: {exc.strerror or exc}")
    if failed:
        result["outputs"]["render_errors"] = failed
        for f in failed:
            warnings.warn(f"{out}: could not render {f}; the results are in {out / json_name}", RenderWarning,
                          stacklevel=2)
    write_json(out / json_name, result)
    release(out)
    return result


class _Undetermined:
    """A value the data did not determine (null in the JSON): an em dash under any format spec."""

    __slots__ = ()

    def __format__(self, spec: str) -> str:
        return "—"

    def __str__(self) -> str:
        return "—"

    __repr__ = __str__

    def __bool__(self) -> bool:
        return False

    def __float__(self) -> float:
        return math.nan

    def _same(self, *_a) -> "_Undetermined":
        return self

    __add__ = __radd__ = __sub__ = __rsub__ = __mul__ = __rmul__ = __truediv__ = __rtruediv__ = _same
    __neg__ = __pos__ = __abs__ = __round__ = _same

    def _false(self, _other) -> bool:
        return False

    __lt__ = __le__ = __gt__ = __ge__ = _false


UNDETERMINED = _Undetermined()


def undetermined_as_dash(data):
    """A copy for rendering, with each null number (an undetermined value) shown as an em dash."""
    if isinstance(data, dict):
        return {k: undetermined_as_dash(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [undetermined_as_dash(v) for v in data]
    if data is None or (isinstance(data, float) and not math.isfinite(data)):
        return UNDETERMINED
    return data


__all__ = ["OutputError", "RenderWarning", "check_file", "check_dir", "claim", "release", "lock_path", "releasing", "abandon_all", "check_space", "once_each", "partial_path", "replacing", "write_json",
           "write_report", "undetermined_as_dash", "UNDETERMINED"]


def inputs_of(paths, *others) -> list[Path]:
    """The files a command reads (recordings, body, model, ...): no output may be one of them."""
    return [Path(p) for p in [*paths, *others] if p is not None and Path(p).exists()]


def once_each(paths: Iterable[str | Path], what: str = "recording") -> list[Path]:
    """The input files, refused when one is given twice (by the same or another name): it would count twice."""
    out: list[Path] = []
    for p in map(Path, paths):
        for q in out:
            if p == q or _same_file(p, q):
                also = "" if str(p) == str(q) else f" (also as {q})"
                raise ValueError(f"{p}: this {what} is given twice{also}; give each {what} once")
        out.append(p)
    return out
