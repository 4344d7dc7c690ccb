"""Where cross-validation tasks run: in this process, in local worker processes, or on Dask.

An executor maps a picklable function over task arguments and yields ``(index, result)`` as
tasks finish, or ``(index, exception)`` for a task that raised, so that a caller can keep every
finished result when another task fails. gtsam holds the GIL and its custom factors do not
pickle, so workers are processes and tasks carry numpy arrays and plain objects.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import tempfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Self

from factorasm.errors import FactorasmError
from factorasm.processes import check_main_guard, exit_with_parent

EXECUTORS = ("local", "dask")


class WorkerDied(FactorasmError):
    """A local worker process died mid-task (killed, out of memory); the pool is gone, and so is
    every task not yet finished."""


class Executor:
    """Runs tasks one after another in this process (``workers=1``, the reference)."""

    workers = 1

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, function: Callable[..., Any], tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        """``(index, result or exception)`` per task, as tasks finish."""
        for index, arguments in enumerate(tasks):
            try:
                yield index, function(*arguments)
            except Exception as error:  # noqa: BLE001 - reported to the caller per task
                yield index, error


WORKER_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""The thread counts a local worker starts with at 1 (:class:`LocalExecutor`)."""


class LocalExecutor(Executor):
    """``workers`` spawned processes (``concurrent.futures``). Spawned workers import the main
    script again, so a script that starts one must keep its code under ``if __name__ ==
    "__main__":``; :func:`check_main_guard` says so before any worker starts. Each worker
    exits as soon as its parent process dies (no orphans). Workers start with one BLAS and
    OpenMP thread each (:data:`WORKER_THREADS`, where the environment does not set them), as
    Dask's nanny starts its workers: N workers each running a 2-thread BLAS on N cores
    oversubscribe them (measured here: two processes each multiplying (60, 190) by (190, 190)
    took 3.4 ms a product with OpenBLAS's default threads, 0.15 ms with one thread each)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._environment: dict[str, str | None] = {}

    def __enter__(self) -> Self:
        check_main_guard()
        self._environment = {name: os.environ.get(name) for name in WORKER_THREADS}
        for name in WORKER_THREADS:
            os.environ.setdefault(name, "1")  # read by each worker as it starts (spawned on demand)
        self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=exit_with_parent)
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._pool is not None
        try:
            self._pool.shutdown(wait=True, cancel_futures=True)
        finally:
            for name, value in self._environment.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value

    def run(self, function: Callable[..., Any], tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        """As :meth:`Executor.run`; an argument object that several tasks share is pickled once
        to a temporary file that each worker loads once, not once per task."""
        assert self._pool is not None, "use the executor in a with block"
        with tempfile.TemporaryDirectory(prefix="factorasm-shared-") as folder:
            handles = {}
            for key, value in _shared_arguments(tasks).items():
                handles[key] = SharedFile(str(Path(folder) / f"{key}.pickle"))
                with open(handles[key].path, "wb") as stream:
                    pickle.dump(value, stream, protocol=pickle.HIGHEST_PROTOCOL)
            futures = {self._pool.submit(_call_with_shared, function, [handles.get(id(a), a) for a in arguments]): index
                       for index, arguments in enumerate(tasks)}
            for future in as_completed(futures):
                error = future.exception()
                if isinstance(error, BrokenProcessPool):
                    raise WorkerDied(f"a worker process died (killed, or out of memory: {error}); the tasks that "
                                     f"finished before are kept, and a resumed run does the rest. If this ran from a "
                                     f"script, keep its code under `if __name__ == \"__main__\":` (workers are "
                                     f"spawned and import the script again), or pass workers=1") from error
                yield futures[future], error if error is not None else future.result()


@dataclass(frozen=True)
class SharedFile:
    """A task argument pickled once to ``path`` (see :meth:`LocalExecutor.run`)."""

    path: str


@lru_cache(maxsize=2)
def _load_shared(path: str) -> Any:
    with open(path, "rb") as stream:
        return pickle.load(stream)


def _call_with_shared(function: Callable[..., Any], arguments: list[Any]) -> Any:
    """Run ``function`` in a worker with its :class:`SharedFile` arguments loaded (once per worker)."""
    return function(*[_load_shared(a.path) if isinstance(a, SharedFile) else a for a in arguments])


class DaskExecutor(Executor):
    """A Dask distributed client: of the scheduler at ``address``, or of a fresh
    ``LocalCluster`` of ``workers`` single-threaded worker processes. Workers must be able to
    import factorasm and read the dataset folder."""

    def __init__(self, workers: int, address: str | None = None) -> None:
        self.workers, self.address = workers, address
        self._client: Any = None
        self._cluster: Any = None

    def __enter__(self) -> Self:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise FactorasmError("--executor dask needs dask's distributed package: "
                                 "pip install 'factorasm[dask]'") from None
        if self.address:
            self._client = Client(self.address)
        else:
            self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self._client = Client(self._cluster)
        return self

    def __exit__(self, *exc: object) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def run(self, function: Callable[..., Any], tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed as dask_completed

        shared = _shared_arguments(tasks)
        scattered = {key: self._client.scatter(value, broadcast=True) for key, value in shared.items()}
        futures = [self._client.submit(function, *[scattered.get(id(a), a) for a in arguments], pure=False)
                   for arguments in tasks]
        index = {future.key: k for k, future in enumerate(futures)}
        for future in dask_completed(futures):
            error = future.exception()
            yield index[future.key], error if error is not None else future.result()


def _shared_arguments(tasks: Sequence[tuple]) -> dict[int, Any]:
    """Argument objects that several tasks pass (the same object, by identity), by ``id``:
    executors send each of them to the workers once instead of once per task."""
    seen: dict[int, tuple[Any, int]] = {}
    for arguments in tasks:
        for value in arguments:
            if not isinstance(value, (str, int, float, bool, type(None))):
                count = seen.get(id(value), (value, 0))[1]
                seen[id(value)] = (value, count + 1)
    return {key: value for key, (value, count) in seen.items() if count > 1}


def make_executor(kind: str, workers: int, address: str | None = None) -> Executor:
    """``"local"`` (``workers`` processes; 1: this process) or ``"dask"``."""
    if kind not in EXECUTORS:
        raise FactorasmError(f"unknown executor {kind!r}; choose from {', '.join(EXECUTORS)}")
    if workers < 1:
        raise FactorasmError(f"workers must be >= 1, got {workers}")
    if kind == "dask":
        return DaskExecutor(workers, address)
    return Executor() if workers == 1 else LocalExecutor(workers)
