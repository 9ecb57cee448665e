"""Where the in-process jobs run: this machine's process pool, a Dask cluster, or a Ray cluster.

Every engine is a ``concurrent.futures.Executor``, so a job (``mtd dataset record``,
``mtd evaluate``) submits the same chunks to any of them. A chunk is decided by its
seeds alone and its result travels back to the driver as data (never through a
worker's disk, which is not the driver's), so the output is the same on every
engine and for any number of workers.

- ``local``: ``ProcessPoolExecutor`` with ``workers`` processes (the default).
- ``dask``: ``Client(address).get_executor()``, Dask's own drop-in executor;
  without an address, a ``LocalCluster`` of ``workers`` single-threaded processes
  on 127.0.0.1 (no dashboard).
- ``ray``: ``ray.init(address)``, each chunk a Ray task, its ``ObjectRef.future()``
  the future (``pip install -e ".[ray]"``).
"""

from __future__ import annotations

import os
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any, Callable, Iterator

ENGINES = ("local", "dask", "ray")


class EngineError(ValueError):
    """An engine that cannot start as asked: the message says what to fix."""


def check_engine(engine: str, address: str | None) -> None:
    """Fail fast on an unknown engine, an address for the local pool, or a cluster library not installed."""
    if engine not in ENGINES:
        raise EngineError(f"unknown engine {engine!r}: choose one of {', '.join(ENGINES)}")
    if engine == "local" and address:
        raise EngineError("--address names a Dask scheduler or a Ray head: use it with --engine dask or ray")
    module = {"dask": "distributed", "ray": "ray"}.get(engine)
    if module:
        try:
            __import__(module)
        except ImportError:
            extra = "scale" if engine == "dask" else "ray"
            raise EngineError(f"--engine {engine} needs {module}: pip install -e '.[{extra}]'") from None


class RayExecutor(Executor):
    """Ray tasks behind the ``Executor`` interface (Ray ships none): one task per ``submit``."""

    def __init__(self) -> None:
        import ray

        self._ray = ray
        self._remote: dict[Callable, Any] = {}

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        task = self._remote.get(fn)
        if task is None:
            task = self._remote[fn] = self._ray.remote(num_cpus=1)(fn)
        return task.remote(*args, **kwargs).future()


@contextmanager
def executor(engine: str = "local", workers: int = 2, address: str | None = None) -> Iterator[Executor]:
    """The engine's executor for the duration of a job; a cluster it started is shut down afterwards."""
    check_engine(engine, address)
    if engine == "local":
        with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
            yield pool
    elif engine == "dask":
        from distributed import Client, LocalCluster

        cluster = None if address else LocalCluster(n_workers=max(1, workers), threads_per_worker=1,
                                                    host="127.0.0.1", dashboard_address=None, processes=True)
        client = Client(address or cluster, set_as_default=False)
        try:
            yield client.get_executor()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # it would report to a public address
        import ray

        started = not ray.is_initialized()
        if started:
            ray.init(address=address, num_cpus=None if address else max(1, workers), include_dashboard=False,
                     log_to_driver=False)
        try:
            yield RayExecutor()
        finally:
            if started:
                ray.shutdown()


def add_engine_arguments(parser: Any) -> None:
    """``--engine`` and ``--address`` for a command that runs chunks (``--workers`` is its own)."""
    parser.add_argument("--engine", choices=ENGINES, default="local",
                        help="where the chunks run: local processes (--workers), a Dask cluster or a Ray cluster "
                             "(docs/hosts.md); the output is the same on each")
    parser.add_argument("--address", help="--engine dask: the scheduler (tcp://IP:8786); ray: the head (IP:6379); "
                                          "none: a cluster of --workers processes on this machine")
