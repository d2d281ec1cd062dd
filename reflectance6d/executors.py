"""``concurrent.futures.Executor`` plumbing: one interface for a laptop and a cluster.

Work over positions and row blocks is written against ``Executor.submit``; which
executor runs it is the caller's choice:

=====================  ======================================================================
spec                   executor
=====================  ======================================================================
``"serial"``           :class:`SerialExecutor`: runs each task at submit, in this process
``"threads[:N]"``      ``ThreadPoolExecutor`` (the relight kernels release the GIL)
``"processes[:N]"``    ``ProcessPoolExecutor`` with the ``forkserver`` start method (never
                       ``fork`` from a process that runs Zarr's I/O threads)
``"dask-local[:N]"``   a ``dask.distributed.LocalCluster`` of N single-threaded worker
                       processes and ``Client.get_executor()``
``"dask:ADDRESS"``     ``Client(ADDRESS).get_executor()`` for a running scheduler
                       (``tcp://host:8786``); workers must have reflectance6d installed and
                       see the field's path
=====================  ======================================================================

``N`` defaults to the number of CPUs. Use :func:`open_executor` as a context manager;
it shuts the executor (and a local cluster) down on exit. Tasks submitted to a process
or Dask executor must be picklable top-level functions with plain arguments (paths,
arrays): the IPC of ``concurrent.futures`` pickles them in memory; nothing is pickled
to disk.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from typing import Callable, Iterable, Iterator

from .errors import ConfigError
from .progress import Progress

__all__ = ["SerialExecutor", "open_executor", "executor_workers", "shares_memory", "run_tasks", "EXECUTOR_SPECS"]

EXECUTOR_SPECS = ("serial", "threads[:N]", "processes[:N]", "dask-local[:N]", "dask:ADDRESS")


class SerialExecutor(Executor):
    """Runs every task immediately in the calling thread (for tests and small fields)."""

    def __init__(self) -> None:
        self._shutdown = False

    def submit(self, fn, /, *args, **kwargs) -> Future:
        if self._shutdown:
            raise RuntimeError("cannot submit to a SerialExecutor after shutdown")
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            f.set_exception(exc)
        return f

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._shutdown = True


def _count(spec: str, default: int) -> int:
    if ":" not in spec:
        return default
    text = spec.split(":", 1)[1]
    if not text.isdigit() or int(text) < 1:
        raise ConfigError(f"executor {spec!r}: worker count {text!r} must be a positive integer")
    return int(text)


@contextlib.contextmanager
def open_executor(spec: str | Executor | None = None, *, preload: Iterable[str] = ()) -> Iterator[Executor]:
    """An executor from a spec string (see the module docstring), shut down on exit.

    An ``Executor`` instance passes through unchanged (and is not shut down).
    ``None`` means ``"serial"``. ``preload`` names modules that worker processes import
    before their first task (the forkserver imports them once for all its workers;
    Dask workers get them as ``preload``), e.g. to load compiled kernels.
    """
    preload = list(preload)
    if isinstance(spec, Executor):
        yield spec
        return
    spec = "serial" if spec is None else str(spec).strip()
    ncpu = os.cpu_count() or 1
    kind = spec.split(":", 1)[0]
    if kind == "serial":
        ex: Executor = SerialExecutor()
        try:
            yield ex
        finally:
            ex.shutdown()
    elif kind == "threads":
        with ThreadPoolExecutor(max_workers=_count(spec, ncpu)) as ex:
            yield ex
    elif kind == "processes":
        method = "forkserver" if sys.platform.startswith("linux") else "spawn"
        ctx = multiprocessing.get_context(method)
        init = None
        if method == "forkserver" and preload:
            ctx.set_forkserver_preload(preload)  # takes effect when the forkserver starts
        elif preload:
            init = _import_modules
        with ProcessPoolExecutor(max_workers=_count(spec, ncpu), mp_context=ctx, initializer=init,
                                 initargs=(preload,) if init else ()) as ex:
            yield ex
    elif kind == "dask-local":
        from dask.distributed import Client, LocalCluster

        n = _count(spec, ncpu)
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                          preload=preload or None) as cluster:
            with Client(cluster) as client:
                yield client.get_executor()
    elif kind == "dask":
        address = spec.split(":", 1)[1] if ":" in spec else ""
        if not address:
            raise ConfigError(f"executor {spec!r} needs a scheduler address, e.g. dask:tcp://host:8786")
        from dask.distributed import Client

        with Client(address) as client:
            yield client.get_executor()
    else:
        raise ConfigError(f"executor {spec!r} is not one of {EXECUTOR_SPECS}")


def _import_modules(names) -> None:
    import importlib

    for name in names:
        importlib.import_module(name)


def executor_workers(executor: Executor) -> int:
    """How many tasks the executor runs at once (best effort; 1 for serial)."""
    if isinstance(executor, SerialExecutor):
        return 1
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int) and n > 0:
        return n
    client = getattr(executor, "_client", None)
    if client is not None:
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:  # noqa: BLE001 - a cluster that cannot answer counts as one
            return 1
    return os.cpu_count() or 1


def shares_memory(executor: Executor) -> bool:
    """Whether the executor runs tasks in this process (serial, a thread pool), so that
    a task may write into an array of the caller's (a disjoint part of it) instead of
    returning a copy."""
    return isinstance(executor, (SerialExecutor, ThreadPoolExecutor))


def run_tasks(
    executor: Executor,
    fn: Callable,
    tasks: Iterable[tuple],
    *,
    label: str = "tasks",
    progress: bool = False,
) -> list:
    """Submit ``fn(*args)`` for every args tuple; return the results in task order.

    Shows a progress line when ``progress``. The first task error is re-raised after
    the remaining futures are cancelled.
    """
    from concurrent.futures import as_completed

    tasks = list(tasks)
    futures = [executor.submit(fn, *args) for args in tasks]
    index = {f: i for i, f in enumerate(futures)}
    results: list = [None] * len(futures)
    with Progress(label, len(futures), enabled=progress) as bar:
        try:
            for f in as_completed(futures):
                results[index[f]] = f.result()
                bar.update()
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return results
