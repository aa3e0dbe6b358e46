"""Where many simulations run (``run``, ``reproduce``, sweeps, tuning): this process, local
processes (default) or a Dask distributed cluster.

Both expose ``map_unordered(function, tasks)``, yielding ``(index, result)`` as tasks finish,
and ``map(function, iterable)`` in order (for scipy's ``workers=``). Results never depend on
the executor: each task carries its own inputs and seeds.

Dask is optional (``pip install pdrbf-pin[distributed]``) and imported only when asked for.
"""

from __future__ import annotations

import concurrent.futures
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from .errors import PdrbfError

#: Seconds allowed to reach a Dask scheduler before giving up.
DASK_CONNECT_TIMEOUT = 5.0


class ExecutorError(PdrbfError):
    """An executor cannot start (missing extra, unreachable scheduler)."""


class Executor:
    """Runs picklable ``function(task)`` calls; use as a context manager."""

    description = ""

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        raise NotImplementedError

    def map(self, function: Callable[[Any], Any], iterable: Iterable[Any]) -> list[Any]:
        tasks = list(iterable)
        results: list[Any] = [None] * len(tasks)
        for index, result in self.map_unordered(function, tasks):
            results[index] = result
        return results

    def close(self) -> None:
        """Release workers (default: nothing to release)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(Executor):
    """In this process, in order (for debugging and for one task)."""

    description = "this process"

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        for index, task in enumerate(tasks):
            yield index, function(task)


class ProcessExecutor(Executor):
    """Local worker processes (all cores by default)."""

    def __init__(self, jobs: int | None = None):
        self.jobs = jobs or os.cpu_count() or 1
        self.description = f"{self.jobs} local processes"
        self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=self.jobs)

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        futures = {self._pool.submit(function, task): i for i, task in enumerate(tasks)}
        try:
            for future in concurrent.futures.as_completed(futures):
                yield futures[future], future.result()
        finally:
            for future in futures:
                future.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """A Dask distributed scheduler at ``address``, or a new ``LocalCluster`` ("local")."""

    def __init__(self, address: str, workers: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError(
                "Dask is not installed; install it with `pip install pdrbf-pin[distributed]`",
                field="--dask",
            ) from None
        self._cluster: Any = None
        try:
            if address == "local":
                self._cluster = LocalCluster(
                    n_workers=workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                )
                self._client = Client(self._cluster, timeout=DASK_CONNECT_TIMEOUT)
            else:
                self._client = Client(address, timeout=DASK_CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            if self._cluster is not None:
                self._cluster.close()
            raise ExecutorError(
                f"cannot reach the Dask scheduler at {address} within "
                f"{DASK_CONNECT_TIMEOUT:g} s ({type(exc).__name__})",
                field="--dask",
            ) from None
        scheduler = self._client.scheduler
        self.description = f"Dask at {getattr(scheduler, 'address', address)}"

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed

        futures = self._client.map(function, list(tasks), pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        for future in as_completed(futures):
            yield index[future.key], future.result()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(jobs: int | None = None, dask: str | None = None) -> Executor:
    """The executor the CLI options ask for."""
    if dask is not None:
        return DaskExecutor(dask, workers=jobs)
    if jobs == 1:
        return SerialExecutor()
    return ProcessExecutor(jobs)
