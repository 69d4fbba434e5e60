"""Where a campaign's tasks run: a local process pool, or a Dask cluster (docs/campaigns.md says why
Dask). Both take Task definitions and hand back small result dicts as they finish, in any order;
the caller stores and orders them."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Iterator

from .spec import Task
from .tasks import run_task

ENGINES = ("local", "dask")


def local(tasks: list[Task], workers: int, workdir: str | None = None) -> Iterator[dict]:
    """The tasks in a pool of `workers` processes; results as they finish."""
    if not tasks:
        return
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futures = {ex.submit(run_task, t, workdir): t for t in tasks}
        try:
            for f in as_completed(futures):
                yield _result(f, futures[f])
        finally:
            for f in futures:
                f.cancel()


def _result(future, task: Task) -> dict:
    """The task's result; a worker that died (killed, out of memory) makes it a failure, not the campaign's end."""
    try:
        return future.result()
    except Exception as exc:
        return {"key": task.key, "label": task.label, "error": f"the worker running it failed: {type(exc).__name__}: {exc}",
                "traceback": "", "seconds": 0.0}


def dask(tasks: list[Task], workers: int, address: str | None = None, workdir: str | None = None) -> Iterator[dict]:
    """The tasks on a Dask cluster: the one at `address` (tcp://host:8786), else a local one of
    `workers` single-threaded worker processes started for this campaign. Each task's Dask key is
    its campaign key, so the cluster never runs one definition twice at once."""
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ValueError("the dask engine needs dask.distributed: pip install 'streamest[campaigns]'") from None
    if not tasks:
        return
    cluster = None
    if address:
        client = Client(address, timeout="20s")
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        futures = {client.submit(run_task, t, workdir, key=f"streamest-task-{t.key}", pure=False): t for t in tasks}
        for f in dask_completed(list(futures)):
            yield _result(f, futures[f])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
