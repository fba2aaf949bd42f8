"""Who runs an experiment's tasks: this process, forked worker processes, or a Dask cluster.

An executor runs ``function(item)`` for every item and yields ``(item,
result)`` as each finishes (:class:`Executor`): :class:`LocalPool` (this
process for ``jobs`` 1, else forked workers with a pipe each, no lock shared)
and :class:`DaskCluster` (a local cluster of worker processes, or an existing
scheduler's).  Interrupts stop the workers at once; an item whose worker died
under it gets a :class:`WorkerDied` result.
"""

from __future__ import annotations

import collections
import ctypes
import hashlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol, cast


#: Seconds to wait for an existing Dask scheduler before giving up.
CONNECT_TIMEOUT_S = 10


#: ``prctl`` option: the signal a process gets when its parent dies (``linux/prctl.h``).
_PR_SET_PDEATHSIG = 1


#: ``progress(fraction)`` of one run in this process (about 100 calls per run).
RunProgress = Callable[[float], None]


class ClusterError(RuntimeError):
    """The cluster could not run a task (not the run's failure).

    The experiment stops, its records kept.
    """


def first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class Executor(Protocol):
    """Runs ``function(item)`` for every item and yields ``(item, result)`` as each finishes."""

    def map(
        self,
        function: Callable[..., Any],
        items: Iterable[Any],
        progress: Callable[[Any], RunProgress | None] | None = None,
    ) -> Iterator[tuple[Any, Any]]:
        """``progress(item)``: the per-run progress callback where the item runs in this process."""
        ...  # pragma: no cover - protocol


class LocalPool:
    """This process (``jobs`` 1) or ``jobs`` forked worker processes with a pipe each.

    No lock shared.

    Workers ignore SIGINT and SIGTERM: an interrupt is the parent's.  On any
    exception in the parent, a ``KeyboardInterrupt`` included, the workers
    are killed at once and the exception passed on.  A worker that dies is
    replaced; its item's result is ``WorkerDied``.  ``inherited`` are file
    descriptors a worker closes (the parent's folder locks).
    """

    def __init__(self, jobs: int = 1, inherited: Iterable[int] = ()) -> None:
        if jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {jobs}")
        self.jobs = jobs
        self.inherited = tuple(inherited)

    def map(
        self,
        function: Callable[..., Any],
        items: Iterable[Any],
        progress: Callable[[Any], RunProgress | None] | None = None,
    ) -> Iterator[tuple[Any, Any]]:
        pending = collections.deque(items)
        if self.jobs == 1 or len(pending) <= 1:
            for item in pending:
                report = None if progress is None else progress(item)
                yield item, (function(item, report) if report is not None else function(item))
            return
        yield from self._parallel(function, pending)

    def _parallel(
        self, function: Callable[..., Any], pending: collections.deque
    ) -> Iterator[tuple[Any, Any]]:
        workers: list[_Worker] = []
        try:
            busy = {}
            for _ in range(min(self.jobs, len(pending))):
                worker = _Worker(function, self.inherited)
                workers.append(worker)
                busy[worker.conn] = worker.give(pending.popleft())
            while busy:
                for conn in multiprocessing.connection.wait(list(busy)):
                    # wait() returns some of the connections it is given
                    worker = busy.pop(cast(multiprocessing.connection.Connection, conn))
                    yield worker.take()
                    if not worker.alive:
                        worker = _Worker(function, self.inherited)
                        workers.append(worker)
                    if pending:
                        busy[worker.conn] = worker.give(pending.popleft())
                    else:
                        worker.stop()
        finally:
            for worker in workers:
                worker.kill()
                worker.join()


@dataclass(frozen=True)
class WorkerDied:
    """The result of an item whose worker process died under it."""

    exitcode: int | None

    def __str__(self) -> str:
        return f"worker process died (exit code {self.exitcode})"


class _Worker:
    """A worker process of :class:`LocalPool`: an item in over its pipe, ``(item, result)`` back."""

    def __init__(self, function: Callable[..., Any], inherited: tuple[int, ...]) -> None:
        context = multiprocessing.get_context("fork")
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_work, args=(function, child, inherited), daemon=True)
        self.process.start()
        child.close()
        self.item: Any = None
        self.alive = True

    def give(self, item: Any) -> "_Worker":
        self.item = item
        self.conn.send(item)
        return self

    def take(self) -> tuple[Any, Any]:
        """The finished item and its result; a dead worker's item with :class:`WorkerDied`."""
        try:
            return self.conn.recv()
        except (EOFError, OSError):
            self.alive = False
            self.process.join()
            return self.item, WorkerDied(self.process.exitcode)

    def stop(self) -> None:
        """No more items: the worker exits."""
        self.conn.send(None)

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()

    def join(self) -> None:
        self.process.join()
        self.conn.close()


def _work(function: Callable[..., Any], conn: Any, inherited: tuple[int, ...]) -> None:
    """A worker's loop: interrupts are the parent's, the inherited descriptors closed.

    Interrupts are ignored here.

    It dies with its parent (Linux ``PR_SET_PDEATHSIG``): an orphan would wait for items forever.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for fd in inherited:
        os.close(fd)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the parent's kill() is what stops them
        pass
    while True:
        try:
            item = conn.recv()
        except EOFError:  # the parent is gone
            return
        if item is None:
            return
        conn.send((item, function(item)))


class DaskCluster:
    """A ``distributed`` client of a new local cluster, or of ``scheduler``.

    The cluster of ``workers`` single-thread processes.

    Used as a context manager (the cluster lives as long as the block).  A
    task whose workers all died under it (``KilledWorker``) yields a
    :class:`WorkerDied`; any other error of a future (a worker that cannot
    unpickle the task, a lost scheduler) is the cluster's, raised as
    :class:`ClusterError`.  Unfinished tasks are cancelled when the
    generator is closed.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        if workers is not None and scheduler is not None:
            raise ValueError(
                "give either workers (a local cluster) or scheduler (an existing one), not both"
            )
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers, self.scheduler = workers, scheduler
        self.client: Any = None

    def __enter__(self) -> "DaskCluster":
        self._stack = _client(self.workers, self.scheduler)
        self.client = self._stack.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stack.__exit__(*exc)
        self.client = None

    def map(
        self,
        function: Callable[..., Any],
        items: Iterable[Any],
        progress: Callable[[Any], RunProgress | None] | None = None,
    ) -> Iterator[tuple[Any, Any]]:
        from distributed import KilledWorker, as_completed

        futures = {
            self.client.submit(function, item, key=dask_key(function, item), pure=False): item
            for item in items
        }
        try:
            for future in as_completed(futures):
                item = futures.pop(future)
                try:
                    yield item, future.result()
                except KilledWorker:
                    yield item, WorkerDied(None)
                except Exception as exc:  # noqa: BLE001 - raised again, as the cluster's
                    raise ClusterError(
                        f"the cluster failed to run {getattr(item, 'label', item)}: "
                        f"{type(exc).__name__}: {first_line(exc)}"
                    ) from exc
                future.release()
        finally:
            self.client.cancel(list(futures))


def dask_key(function: Callable[..., Any], item: Any) -> str:
    """The Dask key of ``function(item)``.

    The same for the same function, arguments and item, else distinct.

    ``function`` is a module function or a ``functools.partial`` of one (its
    bound arguments, an experiment's :class:`Setup`, are part of the key).
    """
    base = getattr(function, "func", function)
    bound = (getattr(function, "args", ()), sorted(getattr(function, "keywords", {}).items()))
    text = repr((base.__module__, base.__qualname__, bound, item))
    return f"qpbench-{hashlib.sha256(text.encode()).hexdigest()[:16]}"


@contextmanager
def _client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ValueError(
                f"cannot reach the Dask scheduler at {scheduler!r}: {first_line(exc)}"
            ) from None
        with client:
            yield client
        return
    with warnings.catch_warnings(), _workers_ignore_sigint():
        warnings.filterwarnings(
            "ignore", message="Port .* is already in use"
        )  # a second cluster here: harmless
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    with cluster, Client(cluster) as client:
        yield client


@contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Worker processes started inside inherit SIGINT ignored.

    Ctrl-C stops the client, which closes them.

    (They also exit when the client's process dies: ``distributed`` ties
    them to their nanny's.)  Only the main thread can change a handler.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def executor(jobs: int = 1, scheduler: str | None = None, inherited: Iterable[int] = ()) -> Any:
    """The executor of an experiment.

    An existing Dask scheduler's, else a :class:`LocalPool` of ``jobs``.

    A context manager either way (entering a local pool does nothing).
    """
    if scheduler is not None:
        return DaskCluster(scheduler=scheduler)
    return _Entered(LocalPool(jobs, inherited))


class _Entered:
    """A :class:`LocalPool` usable as a context manager, like :class:`DaskCluster`."""

    def __init__(self, pool: LocalPool) -> None:
        self.pool = pool

    def __enter__(self) -> LocalPool:
        return self.pool

    def __exit__(self, *exc: Any) -> None:
        return None
