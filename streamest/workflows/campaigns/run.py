"""campaign(): expand the spec, skip what the store already holds, run the rest on the chosen
engine, store each result as it arrives, then aggregate (in spec order) and report."""

from __future__ import annotations

import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable

from . import engines, spec as spec_mod
from .aggregate import aggregate
from .store import Store

Progress = Callable[[int, int, int], None]  # (done, failed, remaining)


def campaign(spec: str | Path, output_dir: str | Path, engine: str = "local", workers: int | None = None,
             address: str | None = None, progress: Progress | None = None, workdir: str | None = None) -> dict:
    """Run a campaign spec into output_dir (resumable: finished tasks are kept and not run again)."""
    if engine not in engines.ENGINES:
        raise ValueError(f"unknown engine {engine!r}; known: {', '.join(engines.ENGINES)} (see docs/campaigns.md)")
    if address and engine != "dask":
        raise ValueError("--address joins a running Dask cluster: it needs --engine dask")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    c = spec_mod.load(spec)
    store = Store(output_dir)
    store.write_json("tasks.json", {"campaign": c.name, "spec": c.source,
                                    "tasks": [{"key": t.key, "label": t.label, **asdict(t)} for t in c.tasks]})
    have = store.done()
    todo = [t for t in c.tasks if t.key not in have]
    say = progress or (lambda _d, _f, _r: None)
    done, failed = len(c.tasks) - len(todo), 0
    say(done, failed, len(todo))
    t0 = time.perf_counter()
    run = (engines.local(todo, workers, workdir) if engine == "local"
           else engines.dask(todo, workers, address, workdir))
    computed = 0
    for r in run:
        store.put(r)
        computed += 1
        if "error" in r:
            failed += 1
        else:
            done += 1
        say(done, failed, len(todo) - computed)
    wall = time.perf_counter() - t0
    results = {t.key: store.get(t.key) for t in c.tasks}
    summary = {"campaign": c.name, "run": c.run, "spec": c.source, "engine": engine, "workers": workers,
               "tasks": {"total": len(c.tasks), "computed": computed, "reused": len(c.tasks) - len(todo),
                         "failed": failed},
               "wall_s": wall, "tasks_per_min": computed / wall * 60.0 if computed and wall > 0 else None,
               "aggregate": aggregate(c, results)}
    store.write_json("summary.json", summary)
    return summary
