"""One runner for every experiment: what a task is, where its record goes, and who runs it.

An experiment (compare, sweep, stress, the floors) is a list of tasks that
share a :class:`Setup` (the scenario file, formulation, plant, duration,
preset, settings; picklable: it travels to worker processes and to Dask),
run by an :class:`Executor`, each finished task recorded atomically in a
:class:`ResultFolder` by the process that started the experiment:

- a :class:`Task` is one closed-loop run (backend, seed) or its h0 = 0 run
  (``baseline``, for ``mu_gain_pct``); :func:`execute` runs one in any
  process and never raises (a crash is the record's ``error``);
- a :class:`ResultFolder` holds ``config.json`` (what the experiment is),
  one record per finished task (:func:`qpbench.experiments.folders.record_path`,
  with its configuration) and the series; it refuses a folder of another
  configuration (naming the key that differs), resumes by skipping the
  tasks it holds, and is locked by one process at a time (:class:`FolderLock`);
- an :class:`Executor` runs a function over items and yields each result as
  it finishes: :class:`LocalPool` (this process, or forked workers with a
  pipe each) or :class:`DaskCluster` (a local cluster of worker processes,
  or an existing scheduler's).  Interrupts stop the workers at once and keep
  every record written before them.
"""

from __future__ import annotations

import collections
import ctypes
import fcntl
import functools
import hashlib
import json
import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from qpbench.backends.base import Backend
from qpbench.backends.registry import backend as make_backend
from qpbench.common.files import json_ready, remove_partial, writable_folder, write_json
from qpbench.experiments import folders
from qpbench.model import effects, initial
from qpbench.model.problem import Problem, load_nominal, resolve_problem_path
from qpbench.sim import harness
from qpbench.sim.plant import PLANTS

#: The lock file of a result folder (:class:`FolderLock`).
LOCK_FILE = ".qpbench.lock"
#: Seconds to wait for an existing Dask scheduler before giving up.
CONNECT_TIMEOUT_S = 10
#: Record keys that are wall-clock timings: they differ between identical runs.
TIMING_KEYS = (*harness.TIMING_KEYS, "wall_s", "cpu_s")
#: ``prctl`` option: the signal a process gets when its parent dies (``linux/prctl.h``).
_PR_SET_PDEATHSIG = 1
#: ``progress(fraction)`` of one run in this process (about 100 calls per run).
RunProgress = Callable[[float], None]


class FolderBusy(ValueError):
    """Another process holds the lock of a result folder."""


class ClusterError(RuntimeError):
    """The cluster could not run a task (not the run's failure): the experiment stops, its records kept."""


# ------------------------------------------------------------------ tasks


@dataclass(frozen=True)
class Setup:
    """What every task of one experiment shares; picklable.

    ``scenario`` is a name in ``problems/`` (resolved by each worker in its
    own installation) or an absolute path (readable at the same path on every
    worker); ``sha256`` is the digest of the file the experiment read, which
    each worker checks against its own.  ``duration`` in seconds (the scenario's unless given).
    ``series_every`` N > 0 keeps every N-th tick of a run's series; 0 none.
    """

    scenario: str
    sha256: str
    formulation: str
    plant: str = "dynamic"
    duration: float | None = None
    preset: str = "default"
    settings: tuple[tuple[str, Any], ...] = ()
    series_every: int = 0

    def problem(self, seed: int) -> Problem:
        """The scenario from the initial state of ``seed`` (the nominal problem compiled once per process)."""
        return initial.apply(nominal_problem(self.scenario, self.formulation, self.sha256), seed)

    def backend(self, name: str) -> Backend:
        """Backend ``name`` with the experiment's preset and settings."""
        return make_backend(name, preset=self.preset, **dict(self.settings))


@dataclass(frozen=True)
class Task:
    """One closed-loop run: ``backend`` from the start of ``seed``, or (``baseline``) its h0 = 0 run."""

    backend: str
    seed: int = 0
    baseline: bool = False

    @property
    def label(self) -> str:
        """Its name on a progress line."""
        seed = f" seed {self.seed}" if self.seed else ""
        return f"{self.backend}{seed}, h0 = 0" if self.baseline else f"{self.backend}{seed}"


@dataclass(frozen=True)
class Outcome:
    """What :func:`execute` returns: the record (a summary, or ``error``) and the series to store, if any."""

    record: dict[str, Any]
    series: dict[str, Any] | None = None


def make_setup(scenario: str | Path, formulation: str | None = None, plant: str = "dynamic",
               duration: float | None = None, seed: int = 0, preset: str = "default",
               settings: dict[str, Any] | None = None, series_every: int = 0) -> Setup:
    """Load the scenario here (every input error surfaces now, before any task) and describe it for the workers."""
    path = resolve_problem_path(scenario)
    nominal = load_nominal(path, formulation)
    initial.apply(nominal, seed)  # the [initial] section's own checks
    harness.run_ticks(nominal, duration)  # a finite duration, and a run small enough to hold (docs/cli.md)
    duration = nominal.duration if duration is None else float(duration)
    if plant not in PLANTS:
        raise ValueError(f"unknown plant {plant!r}; choose one of {', '.join(PLANTS)}")
    effects.check_plant(nominal.settings, plant, str(path))
    shipped = not Path(scenario).exists() and Path(scenario).suffix != ".toml"
    return Setup(scenario=str(scenario) if shipped else str(path.resolve()), sha256=file_sha256(path),
                 formulation=nominal.formulation, plant=plant, duration=duration, preset=preset,
                 settings=tuple((settings or {}).items()), series_every=series_every)


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.lru_cache(maxsize=4)
def nominal_problem(ref: str, formulation: str, sha256: str) -> Problem:
    """The scenario ``ref`` loaded and compiled once per process, checked against the experiment's digest."""
    path = resolve_problem_path(ref)
    if file_sha256(path) != sha256:
        raise ValueError(f"{path} here differs from the experiment's scenario file (sha256)")
    return load_nominal(path, formulation)


def execute(setup: Setup, task: Task, progress: RunProgress | None = None) -> Outcome:
    """One task, in any process: the run's record (its summary and start offsets) and its series.

    A baseline's record is ``{"backend", "seed", "mu_baseline"}``.  Never
    raises: a crash is the record's ``error``.
    """
    start, cpu = time.perf_counter(), time.process_time()
    record: dict[str, Any] = {"problem": None, "backend": task.backend, "formulation": setup.formulation,
                              "plant": setup.plant, "duration_s": setup.duration, "seed": task.seed, "error": None}
    series = None
    try:
        problem = setup.problem(task.seed)
        record["problem"] = problem.name
        backend = setup.backend(task.backend)
        if task.baseline:
            mu = harness.baseline_mu_mean(problem, backend, plant=setup.plant, duration=setup.duration,
                                          progress=progress)
            return Outcome(json_ready({k: v for k, v in record.items() if k != "error"} | {"mu_baseline": mu}))
        record.update(initial.start_offsets(problem))
        result = harness.run(problem, backend, plant=setup.plant, duration=setup.duration, seed=task.seed,
                             progress=progress)
        record.update(result.summary)
        record["backend"] = task.backend
        if setup.series_every:
            series = folders.decimate(result.series, setup.series_every)
    except Exception as exc:  # noqa: BLE001 - recorded, the experiment goes on
        record["error"] = f"{type(exc).__name__}: {_first_line(exc)}"
    record["wall_s"], record["cpu_s"] = time.perf_counter() - start, time.process_time() - cpu
    record["worker"] = _worker_address()
    if record["error"] is None:
        del record["error"]  # a record has an ``error`` only where the run crashed
    return Outcome(json_ready(record), series)


def _worker_address() -> str | None:
    """The Dask worker running this task, if one is."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):  # called outside a worker (this process, a local pool)
        return None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# ------------------------------------------------------------------ result folders


class FolderLock:
    """An exclusive lock on a result folder (``fcntl.flock`` on :data:`LOCK_FILE`), held by one process at a time.

    Entering raises :class:`FolderBusy` at once, naming the holder's pid,
    if another process holds it.  The kernel releases it when the holder
    exits, however it exits; the lock file itself stays.
    """

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / LOCK_FILE
        self.fd: int | None = None

    def __enter__(self) -> "FolderLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise FolderBusy(f"{self.path.parent} is in use by another qpbench process (pid {holder}): "
                             "wait for it to finish, or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the lock
            self.fd = None


class ResultFolder:
    """A result folder of one configuration: its records, the tasks it holds, the lock.

    ``config`` is what the folder holds results of (``config.json``; every
    record carries it too).  :meth:`open` checks the folder against it and
    takes the lock; only the process that opened it writes records.
    """

    def __init__(self, out: str | Path, config: dict[str, Any]) -> None:
        self.out = Path(out)
        self.config = json.loads(json.dumps(json_ready(config)))  # as it reads back from the file
        self.lock = FolderLock(self.out)

    @contextmanager
    def open(self, rerun: bool = False) -> Iterator["ResultFolder"]:
        """Check, lock and write ``config.json``; a folder of another configuration is refused unless ``rerun``."""
        writable_folder(self.out).mkdir(parents=True, exist_ok=True)
        with self.lock:
            if not rerun:
                self.check()
            write_json(self.out / "config.json", self.config)
            yield self

    #: Keys of a configuration that say where the scenario file is, not what it is (its digest does).
    LOCATION_KEYS = ("scenario", "source")

    def check(self) -> None:
        """``ValueError`` naming the first key whose value differs from ``config.json``'s (reads, writes nothing).

        :data:`LOCATION_KEYS` are not compared: a scenario given by name or by path is the same file.
        """
        path = self.out / "config.json"
        if not path.exists():
            if self.out.is_dir() and any(p.name != LOCK_FILE for p in self.out.iterdir()):
                raise ValueError(f"{self.out} is not empty and holds no results (no config.json); use another --out")
            return
        try:
            previous = json.loads(path.read_text())
        except ValueError:
            raise ValueError(f"{path}: not valid JSON; use another --out") from None
        for key in dict.fromkeys([*self.config, *previous]):
            if key not in self.LOCATION_KEYS and previous.get(key) != self.config.get(key):
                raise ValueError(f"{self.out} holds results of another configuration ({key}: {previous.get(key)!r} "
                                 f"there, {self.config.get(key)!r} now); pass --rerun or another --out")

    def done(self, backend: str, seed: int = 0) -> bool:
        """Whether the folder holds a finished (not crashed) run of ``backend`` from ``seed`` of its configuration."""
        record = folders.read_record(self.out, backend, seed)
        return record is not None and not record.get("error") and self.same(record.get("config"))

    def same(self, config: dict[str, Any] | None) -> bool:
        """Whether ``config`` (a record's) is the folder's, :data:`LOCATION_KEYS` aside."""
        if not isinstance(config, dict):
            return False
        keys = (set(config) | set(self.config)) - set(self.LOCATION_KEYS)
        return all(config.get(k) == self.config.get(k) for k in keys)

    def write(self, record: dict[str, Any], series: dict[str, Any] | None = None) -> dict[str, Any]:
        """Record a finished run (its series first), with the folder's configuration; the record."""
        if series is not None:
            folders.write_series(self.out, record["backend"], series, record.get("seed", 0))
        record = {**record, "config": self.config}
        write_json(folders.record_path(self.out, record["backend"], record.get("seed", 0)), record)
        return json_ready(record)

    def records(self) -> list[dict[str, Any]]:
        """Every record of the folder's configuration, by backend then seed."""
        return [r for r in folders.load_records(self.out) if self.same(r.get("config"))]

    def records_of(self, task: Task) -> dict[str, Any] | None:
        """The record of ``task``'s run (after it is written), None before."""
        return folders.read_record(self.out, task.backend, task.seed)


# ------------------------------------------------------------------ executors


class Executor(Protocol):
    """Runs ``function(item)`` for every item and yields ``(item, result)`` as each finishes."""

    def map(self, function: Callable[..., Any], items: Iterable[Any],
            progress: Callable[[Any], RunProgress | None] | None = None) -> Iterator[tuple[Any, Any]]:
        """``progress(item)`` is the per-run progress callback where the item runs in this process."""
        ...  # pragma: no cover - protocol


class LocalPool:
    """This process (``jobs`` 1) or ``jobs`` forked worker processes with a pipe each (no lock shared).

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

    def map(self, function: Callable[..., Any], items: Iterable[Any],
            progress: Callable[[Any], RunProgress | None] | None = None) -> Iterator[tuple[Any, Any]]:
        pending = collections.deque(items)
        if self.jobs == 1 or len(pending) <= 1:
            for item in pending:
                report = None if progress is None else progress(item)
                yield item, (function(item, report) if report is not None else function(item))
            return
        yield from self._parallel(function, pending)

    def _parallel(self, function: Callable[..., Any], pending: collections.deque) -> Iterator[tuple[Any, Any]]:
        workers: list[_Worker] = []
        try:
            busy = {}
            for _ in range(min(self.jobs, len(pending))):
                worker = _Worker(function, self.inherited)
                workers.append(worker)
                busy[worker.conn] = worker.give(pending.popleft())
            while busy:
                for conn in multiprocessing.connection.wait(list(busy)):
                    worker = busy.pop(conn)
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
    """A worker's loop: interrupts are the parent's (ignored here), the inherited descriptors closed.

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
    """A ``distributed`` client: of a new local cluster of ``workers`` single-thread processes, or of ``scheduler``.

    Used as a context manager (the cluster lives as long as the block).  A
    task whose workers all died under it (``KilledWorker``) yields a
    :class:`WorkerDied`; any other error of a future (a worker that cannot
    unpickle the task, a lost scheduler) is the cluster's, raised as
    :class:`ClusterError`.  Unfinished tasks are cancelled when the
    generator is closed.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        if workers is not None and scheduler is not None:
            raise ValueError("give either workers (a local cluster) or scheduler (an existing one), not both")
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

    def map(self, function: Callable[..., Any], items: Iterable[Any],
            progress: Callable[[Any], RunProgress | None] | None = None) -> Iterator[tuple[Any, Any]]:
        from distributed import KilledWorker, as_completed

        futures = {self.client.submit(function, item, key=dask_key(function, item), pure=False): item
                   for item in items}
        try:
            for future in as_completed(futures):
                item = futures.pop(future)
                try:
                    yield item, future.result()
                except KilledWorker:
                    yield item, WorkerDied(None)
                except Exception as exc:  # noqa: BLE001 - raised again, as the cluster's
                    raise ClusterError(f"the cluster failed to run {getattr(item, 'label', item)}: "
                                       f"{type(exc).__name__}: {_first_line(exc)}") from exc
                future.release()
        finally:
            self.client.cancel(list(futures))


def dask_key(function: Callable[..., Any], item: Any) -> str:
    """The Dask key of ``function(item)``: the same for the same function, arguments and item, else distinct.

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
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r}: {_first_line(exc)}") from None
        with client:
            yield client
        return
    with warnings.catch_warnings(), _workers_ignore_sigint():
        warnings.filterwarnings("ignore", message="Port .* is already in use")  # a second cluster here: harmless
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    with cluster, Client(cluster) as client:
        yield client


@contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Worker processes started inside inherit SIGINT ignored: Ctrl-C stops the client, which closes them.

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
    """The executor of an experiment: an existing Dask scheduler's, else a :class:`LocalPool` of ``jobs``.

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


def longest_first(tasks: list[Task], out: Path) -> list[Task]:
    """``tasks`` by decreasing expected duration (longest processing time first), for a parallel pool.

    A run's expected duration (and its baseline's) is ``ticks x tick_us_median``
    of the backend's previous run recorded in ``out`` (the one ``--rerun``
    replaces): measured on this machine for these backends, it needs no
    per-backend figure that goes stale.  Backends without one (never run,
    crashed) go first, in the given order: a long task started last is what
    stretches a parallel run.  The sort is stable, so a run and its baseline
    stay together.
    """
    seconds = {(t.backend, t.seed): _previous_seconds(out, t.backend, t.seed) for t in tasks}
    return sorted(tasks, key=lambda t: -seconds[(t.backend, t.seed)])


def _previous_seconds(out: Path, backend: str, seed: int) -> float:
    """``ticks x tick_us_median`` (s) of the run recorded in ``out``; inf if there is none."""
    record = folders.read_record(out, backend, seed)
    try:
        return record["ticks"] * record["tick_us_median"] * 1e-6
    except (KeyError, TypeError):  # no record, a crash record
        return math.inf


def run(setup: Setup, tasks: list[Task], folder: ResultFolder, pool: Any,
        progress: Callable[[Task, float, int, int], None] | None = None,
        order: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Run ``tasks`` with ``pool`` and record each finished one in ``folder``; the records made now.

    A baseline's result is kept until its run's is in, then the two make one
    record (``mu_gain_pct``).  ``progress(task, fraction, done, total)``:
    per run in this process, and once per finished task.  ``order`` gives a
    record its table row (``order``).  On an exception (an interrupt
    included) the temporary files of unfinished writes are removed; every
    record written before it is kept.
    """
    pending = collections.Counter((t.backend, t.seed) for t in tasks)
    parts: dict[tuple[str, int], dict[bool, Outcome]] = collections.defaultdict(dict)
    written: list[dict[str, Any]] = []
    total, done = len(tasks), 0

    def live(task: Task) -> RunProgress | None:
        if progress is None:
            return None
        return lambda fraction: progress(task, fraction, done, total)

    try:
        for task, outcome in pool.map(functools.partial(execute, setup), tasks, live):
            done += 1
            if isinstance(outcome, WorkerDied):
                outcome = Outcome({"backend": task.backend, "seed": task.seed, "error": str(outcome)})
            key = (task.backend, task.seed)
            parts[key][task.baseline] = outcome
            pending[key] -= 1
            if pending[key] == 0:
                run_outcome, baseline = parts[key][False], parts.pop(key).get(True)
                record = combined(run_outcome.record, baseline)
                if order is not None:
                    record["order"] = order.get(task.backend, len(order))
                written.append(folder.write(record, run_outcome.series))
            if progress is not None:
                progress(task, 1.0, done, total)
    except BaseException:
        remove_partial(folder.out)
        raise
    return written


def combined(record: dict[str, Any], baseline: Outcome | None) -> dict[str, Any]:
    """A run's record with ``mu_gain_pct`` from its baseline's ``mu_baseline``, or the crash of either."""
    if baseline is None or record.get("error"):
        return record
    if baseline.record.get("error"):
        return {**record, "error": f"mu baseline: {baseline.record['error']}"}
    return harness.with_mu_gain(record, baseline.record["mu_baseline"])
