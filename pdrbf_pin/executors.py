"""Where many simulations run (``run``, ``reproduce``, sweeps, tuning): this process, local
processes (default) or a Dask distributed cluster.

Both expose ``map_unordered(function, tasks)``, yielding ``(index, result)`` as tasks finish,
and ``map(function, iterable)`` in order (for scipy's ``workers=``). Results never depend on
the executor: each task carries its own inputs and seeds.

Dask is optional (``pip install pdrbf-pin[distributed]``) and imported only when asked for.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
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
    """A Dask distributed scheduler at ``address``, or a new ``LocalCluster`` ("local").

    A lost worker costs nothing but time: Dask runs its tasks again elsewhere (each task
    carries its inputs and seeds, so the results are the same). A lost scheduler ends
    :meth:`map_unordered` with an :class:`ExecutorError`; what was received before stays
    with the caller. ``quiet`` silences Dask's own log lines below CRITICAL (the command
    line reports failures itself).
    """

    def __init__(self, address: str, workers: int | None = None, *, quiet: bool = False):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError(
                "Dask is not installed; install it with `pip install pdrbf-pin[distributed]`",
                field="--dask",
            ) from None
        if quiet:  # Dask sets levels per logger (distributed.client, ...): each of them
            for name in ["distributed", "tornado", *logging.root.manager.loggerDict]:
                if name.split(".")[0] in ("distributed", "tornado"):
                    logging.getLogger(name).setLevel(logging.CRITICAL)
        self.address = address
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
        self.address = str(getattr(scheduler, "address", address))
        self.description = f"Dask at {self.address}"

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        from distributed import KilledWorker, as_completed
        from distributed.comm.core import CommClosedError

        futures: list[Any] = []
        try:
            futures = self._client.map(function, list(tasks), pure=False)
            index = {future.key: i for i, future in enumerate(futures)}
            for future in as_completed(futures):
                yield index[future.key], future.result()
        except PdrbfError:
            raise  # a task's own error, as it would be raised locally
        except concurrent.futures.CancelledError as exc:
            raise self._lost(exc) from exc
        except (OSError, TimeoutError) as exc:
            # A closed connection to the scheduler is lost contact, even while the client
            # still says "running" (it notices a moment later); any other OSError with the
            # client running is a task's own error.
            if self._client.status == "running" and not isinstance(exc, CommClosedError):
                raise
            raise self._lost(exc) from exc
        except KilledWorker as exc:
            raise ExecutorError(
                f"a task ended every Dask worker that ran it ({exc})", field="--dask"
            ) from exc
        finally:
            if futures and self._client.status == "running":
                with contextlib.suppress(Exception):
                    self._client.cancel(futures)

    def _lost(self, exc: BaseException) -> ExecutorError:
        return ExecutorError(
            f"lost the Dask scheduler at {self.address} ({type(exc).__name__})", field="--dask"
        )

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._client.close(timeout=DASK_CONNECT_TIMEOUT)
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()


def make_executor(jobs: int | None = None, dask: str | None = None) -> Executor:
    """The executor the CLI options ask for (Dask's own log lines silenced: see
    :class:`DaskExecutor`)."""
    if dask is not None:
        return DaskExecutor(dask, workers=jobs, quiet=True)
    if jobs == 1:
        return SerialExecutor()
    return ProcessExecutor(jobs)
