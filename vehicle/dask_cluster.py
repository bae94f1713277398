"""A Dask client for many independent tasks: an embedded ``LocalCluster``, or a cluster
started apart. Both users of a cluster share it: ``trasse batch`` (one drive per task) and
``trasse eval --workers/--scheduler`` (one scenario drive, sweep value or track per task).

Everything cluster-shaped is Dask's: scheduling, restarting a dead worker (the nanny), and
rescheduling its tasks until ``distributed.scheduler.allowed-failures`` (default 3) is spent,
after which the task's future raises ``KilledWorker``. This module only starts or connects,
hands out tasks, and turns each finished future into (item, result) or (item, exception).
Dask is the optional extra ``trasse[fleet]``: it is imported inside the functions only, so
``trasse --help`` and every serial command run without it.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

from vehicle.errors import TrasseError, UsageError

__all__ = ["FLEET_INSTALL_HINT", "connect", "default_workers", "describe_failure",
           "on_each_worker", "require_dask", "run_tasks", "worker_count"]

T = TypeVar("T")

FLEET_INSTALL_HINT = ("pip install 'trasse[fleet]' (or ./dev in a checkout, which installs "
                      "it into .venv)")
_WORKER_WAIT_S = 60


def require_dask(command: str, also: tuple[str, ...] = ()) -> None:
    """Raise a usage error naming the install command when ``dask.distributed`` (or one of the
    modules in ``also``, e.g. ``pyarrow``) is missing; ``command`` says who needs them."""
    missing = []
    for module in ("distributed", *also):
        try:
            __import__(module)
        except ImportError:
            missing.append("dask[distributed]" if module == "distributed" else module)
    if missing:
        raise UsageError(f"{command} needs {' and '.join(missing)}, which "
                         f"{'is' if len(missing) == 1 else 'are'} not installed: "
                         f"{FLEET_INSTALL_HINT}")


def default_workers() -> int:
    """One worker process per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler`` (an address such as ``tcp://host:8786`` or a
    scheduler file a ``dask scheduler --scheduler-file`` wrote), or else to a new
    ``LocalCluster`` of ``workers`` single-threaded processes on 127.0.0.1, stopped on exit.

    Single-threaded processes because matching is pure Python holding the GIL: threads would
    queue behind each other, processes run side by side.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is None:
        n = workers or default_workers()
        # worker-saturation 1.0: a worker holds only the drive it is matching, never one
        # queued behind it, so when a drive kills its worker no innocent drive is blamed
        # (each task on a dying worker counts against allowed-failures)
        with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   silence_logs=logging.ERROR)
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    # Dask's own connect timeout (distributed.comm.timeouts.connect, DASK_DISTRIBUTED__COMM__
    # TIMEOUTS__CONNECT in the environment): the client keeps retrying until it runs out
    timeout = dask.config.get("distributed.comm.timeouts.connect")
    kwargs: dict[str, Any] = {"timeout": timeout}
    if Path(scheduler).is_file():
        kwargs["scheduler_file"] = scheduler
    else:
        kwargs["address"] = scheduler
    try:
        client = Client(**kwargs)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler "
                         f"within {timeout} ({type(exc).__name__}: {exc})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=_WORKER_WAIT_S)
        except (TimeoutError, OSError) as exc:
            raise TrasseError(f"--scheduler {scheduler}: no worker joined within "
                              f"{_WORKER_WAIT_S} s; start some with "
                              f"`dask worker {scheduler}` ({exc})") from None
        yield client
    finally:
        client.close()


def worker_count(client: Any) -> int:
    return len(client.scheduler_info().get("workers", {}))


def on_each_worker(client: Any, fn: Callable[..., T], *args: Any) -> dict[str, T]:
    """Run ``fn(*args)`` once on every worker as an ordinary task (in the worker's thread pool,
    so a long map load does not block its heartbeat as ``client.run`` would)."""
    addresses = list(client.scheduler_info()["workers"])
    futures = {addr: client.submit(fn, *args, workers=[addr], allow_other_workers=False,
                                   pure=False, key=f"trasse-prepare-{i}-{os.getpid()}")
               for i, addr in enumerate(addresses)}
    return {addr: fut.result() for addr, fut in futures.items()}


def run_tasks(client: Any, fn: Callable[..., T], items: Sequence[Any],
              args: Callable[[Any], tuple[Any, ...]], *, name: str = "trasse-task"
              ) -> Iterator[tuple[Any, T | None, BaseException | None]]:
    """Submit ``fn(*args(item))`` for every item; yield ``(item, result, None)`` or
    ``(item, None, exception)`` in the order they finish.

    Arguments travel with each task (not scattered once): scattered data lives only on
    workers and is lost with the last one holding it, and a dead worker is what Dask must be
    able to retry. On an exception from the caller (Ctrl-C) the tasks still queued are
    cancelled.
    """
    from distributed import as_completed

    futures = {}
    for i, item in enumerate(items):
        fut = client.submit(fn, *args(item), key=f"{name}-{i}-{os.getpid()}", pure=False)
        futures[fut.key] = (fut, item)
    try:
        for fut in as_completed([f for f, _ in futures.values()]):
            item = futures[fut.key][1]
            try:
                result = fut.result()
            except Exception as exc:  # KilledWorker, a lost scheduler, a task's own bug
                yield item, None, exc
            else:
                yield item, result, None
            fut.release()
    finally:
        pending = [f for f, _ in futures.values() if not f.done()]
        if pending:
            client.cancel(pending)


def describe_failure(exc: BaseException, doing: str) -> str:
    """One line for a task that ended without a result (``doing``: what the worker was at)."""
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        tries = getattr(exc, "allowed_failures", None)
        times = f"{tries + 1} times" if tries is not None else "on every try"
        return (f"the worker {doing} died {times} (out of memory, or killed); "
                "see the worker logs")
    return f"task failed ({type(exc).__name__}: {exc})"
