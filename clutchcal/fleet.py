"""Running one job per log over a fleet of logs: in this process, on local worker
processes, or on a dask.distributed cluster.

The unit of work is one log file: the job reads it there, computes, and returns what
the caller needs (a log's estimates and metrics; or the log itself, for commands that
analyse all logs together), so only the results cross process boundaries. Results come
back in the order of the inputs whatever order they finish in, so the outputs of a
fleet run are deterministic.

Choose where it runs with ``workers`` and ``scheduler``:

- neither: in this process, one log after the other (the default; no overhead);
- ``workers=N``: ``N`` local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`);
- ``scheduler="tcp://host:8786"``: an existing dask.distributed cluster
  (``pip install 'clutchcal[cluster]'``); ``scheduler="local"`` starts a
  :class:`distributed.LocalCluster` with ``workers`` processes, for trying it out.

The job must be picklable (a module-level function, or a :func:`functools.partial` of
one). A :class:`~clutchcal.errors.ClutchcalError` raised by a job reaches the caller as
it is, naming its file.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from clutchcal.errors import ClutchcalError

T = TypeVar("T")
R = TypeVar("R")


def _progress(done: int, total: int, enabled: bool) -> None:
    if enabled:
        sys.stderr.write(f"\r{done}/{total} logs")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def map_logs(job: Callable[[T], R], items: Sequence[T] | Iterable[T], *,
             workers: int | None = None, scheduler: str | None = None,
             progress: bool | None = None, connect_timeout: float = 10.0) -> list[R]:
    """``[job(item) for item in items]``, here, on local processes or on a cluster.

    Parameters
    ----------
    job
        A picklable function of one item (e.g. a log path).
    items
        The items, typically log paths.
    workers
        Local worker processes; ``None`` or 1 runs in this process. With
        ``scheduler="local"``, the number of processes of the local dask cluster.
    scheduler
        Address of a dask.distributed scheduler, or ``"local"``.
    progress
        Show ``k/n logs`` on stderr; default: when stderr is a terminal.
    connect_timeout
        Seconds to wait for a remote scheduler.

    Returns
    -------
    list
        The results, in the order of ``items``.
    """
    items = list(items)
    show = sys.stderr.isatty() if progress is None else progress
    if workers is not None and workers < 1:
        raise ClutchcalError(f"workers must be >= 1, got {workers}")
    if scheduler:
        return _map_dask(job, items, scheduler=scheduler, workers=workers, show=show,
                         timeout=connect_timeout)
    if not workers or workers == 1 or len(items) <= 1:
        out = []
        for i, item in enumerate(items):
            out.append(job(item))
            _progress(i + 1, len(items), show)
        return out
    with ProcessPoolExecutor(max_workers=min(workers, len(items))) as pool:
        futures = [pool.submit(job, item) for item in items]
        out = []
        for i, f in enumerate(futures):
            out.append(f.result())  # re-raises the job's own exception
            _progress(i + 1, len(items), show)
        return out


def _map_dask(job: Callable[[Any], R], items: list, *, scheduler: str,
              workers: int | None, show: bool, timeout: float) -> list[R]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ClutchcalError("dask.distributed is not installed",
                             hint="pip install 'clutchcal[cluster]'") from None
    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=f"{timeout}s")
            except (OSError, TimeoutError) as e:
                raise ClutchcalError(f"cannot reach the dask scheduler {scheduler}: {e}",
                                     hint="start one with `dask scheduler`, or use "
                                     "--scheduler local") from None
        with client:
            futures = client.map(job, items, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            out: list[Any] = [None] * len(items)
            for done, f in enumerate(as_completed(futures), 1):
                out[index[f.key]] = f.result()  # re-raises the job's exception
                _progress(done, len(items), show)
            return out
    finally:
        if cluster is not None:
            cluster.close()
