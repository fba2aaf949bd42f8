"""The comparison engine: several backends in closed loop on one scenario, into one result folder.

``qpbench.compare(problem, backends, out, ...)`` checks everything it can
before the first run (the problem, every backend with its preset and
settings, the length of the runs, that ``out`` can be written), takes the
folder's lock, runs every backend (and, with ``mu_gain``, its h0 = 0 run for
``mu_gain_pct``), each run a task, in this process or in ``jobs`` worker
processes, longest first; it records every finished run in ``out/runs/``
with its configuration (resume reads them), writes its time series to
``out/series/`` and renders the folder (:func:`render`).  ``qpbench compare``
(``docs/cli.md``) is a thin layer over it.

Interrupts lose nothing and mix nothing:

- a ``KeyboardInterrupt`` (Ctrl-C; the CLI maps SIGTERM to it too) kills
  the worker processes at once (they ignore SIGINT and SIGTERM, so that a
  signal to the process group reaches only this process) and removes the
  temporary files of the writes they were in; every run recorded before it
  is kept and the same call resumes;
- a run is kept only if its recorded configuration (:func:`config_of`) is the
  folder's; :func:`render` leaves out, and names, runs of another
  configuration, so a summary never mixes two;
- a second process on the same folder is refused (:class:`FolderLock`).

Layout of a result folder: see :mod:`qpbench.results`.
"""

from __future__ import annotations

import collections
import fcntl
import json
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpbench import effects, harness, html_report, results
from qpbench.backend import Backend
from qpbench.problem import Problem, load_problem
from qpbench.registry import backend as make_backend
from qpbench.registry import backends as registry

#: ``progress(label, fraction, done, total)``: task ``label`` is ``fraction`` done (0 to 1; about 100 calls
#: per task run in this process, one call with 1.0 when a task finishes in a worker process), and ``done``
#: of the comparison's ``total`` tasks are finished.
ProgressCallback = Callable[[str, float, int, int], None]
#: The lock file of a result folder (:class:`FolderLock`).
LOCK_FILE = ".qpbench.lock"


class FolderBusy(ValueError):
    """Another process holds the lock of a result folder."""


@dataclass(frozen=True)
class RunTask:
    """One closed-loop run of a comparison: a backend's, or (``baseline``) its h0 = 0 run for ``mu_gain_pct``."""

    order: int
    name: str
    baseline: bool = False

    @property
    def label(self) -> str:
        """Its name on a progress bar."""
        return f"{self.name}, h0 = 0" if self.baseline else self.name


@dataclass(frozen=True)
class RunJob:
    """What every run of one comparison shares; picklable, for worker processes."""

    source: str
    formulation: str
    plant: str
    duration: float | None
    seed: int
    mu_gain: bool
    out: str
    series_every: int = 1
    preset: str = "default"
    settings: tuple[tuple[str, Any], ...] = ()
    config: tuple[tuple[str, Any], ...] = ()

    def backend(self, name: str) -> Backend:
        """Backend ``name`` with the comparison's preset and settings."""
        return make_backend(name, preset=self.preset, **dict(self.settings))

    def execute(self, task: RunTask) -> dict[str, Any]:
        """One task in a worker process (which loads the problem itself)."""
        problem = load_problem(self.source, formulation=self.formulation, seed=self.seed)
        return execute(problem, task, self, None)

    def finish(self, order: int, summary: dict[str, Any]) -> dict[str, Any]:
        """Record a finished run with its configuration (resume reads these files); return the record.

        A backend already recorded in the folder keeps its row (its previous
        ``order``), so that redoing one run does not reorder the tables.
        """
        path = run_file(Path(self.out), summary["backend"])
        record = {**summary, "order": _previous_order(path, order), "config": dict(self.config)}
        results.write_json(path, record)
        return results.json_ready(record)


@dataclass
class Comparison:
    """What :func:`compare` did: the folder, its configuration, the backends run and kept, the records.

    ``summaries`` and ``title`` are the rendered folder's (:func:`render`),
    ``left_out`` the backends whose runs in the folder are of another
    configuration (not in the summary).
    """

    out: Path
    config: dict[str, Any]
    ran: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)
    summaries: list[dict[str, Any]] = field(default_factory=list)
    title: str = ""
    left_out: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Rendered:
    """What :func:`render` wrote: the summaries (table order), the title, and the runs left out."""

    summaries: list[dict[str, Any]]
    title: str
    left_out: list[str]


def config_of(problem: Problem, plant: str, duration: float | None, seed: int, mu_gain: bool,
              preset: str = "default", settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """What a result folder holds results of (``config.json``, and ``config`` of every run file)."""
    config = {
        "problem": problem.name, "source": str(problem.source), "formulation": problem.formulation,
        "plant": plant, "duration_s": duration or problem.duration, "seed": seed, "mu_gain": mu_gain,
        "preset": preset, "settings": settings or {},
    }
    return json.loads(json.dumps(results.json_ready(config)))  # as it reads back from the files


def resolve_backends(names: Sequence[str], preset: str = "default", settings: dict[str, Any] | None = None) -> list[str]:
    """``names`` as backend names (aliases resolved, each once, in order), each created once to check it.

    Raises ``ValueError`` for an unknown or unavailable backend, a bad preset,
    an unknown setting or solver option: before any run starts.
    """
    resolved = list(dict.fromkeys(registry().resolve(name) for name in names))
    if not resolved:
        raise ValueError("no backend to compare")
    for name in resolved:
        make_backend(name, preset=preset, **(settings or {}))
    return resolved


def compare(
    problem: str | Path | Problem,
    backends: Sequence[str],
    out: str | Path | None = None,
    *,
    plant: str = "dynamic",
    formulation: str | None = None,
    duration: float | None = None,
    seed: int = 0,
    mu_gain: bool = True,
    jobs: int = 1,
    series_every: int = 1,
    rerun: bool = False,
    preset: str = "default",
    settings: dict[str, Any] | None = None,
    progress: ProgressCallback | None = None,
    render_folder: bool = True,
) -> Comparison:
    """Run ``backends`` in closed loop on ``problem`` and record each run in ``out``.

    Parameters
    ----------
    problem
        A scenario name or path, or a loaded :class:`Problem` (worker
        processes reload it from its source file, formulation and ``seed``).
    backends
        Backend names or aliases, in table order (each run once).
    out
        The result folder (default ``out/PROBLEM-FORMULATION``).
    plant, formulation, duration, seed
        As for :func:`qpbench.run`.
    mu_gain
        Also run each backend with h0 = 0 (a task of its own) to fill ``mu_gain_pct``.
    jobs
        Worker processes; 1 runs every task here, in order.
    series_every
        Store every N-th tick of the time series (the summary uses every tick).
    rerun
        Redo runs already finished in ``out`` (and accept a folder of another configuration).
    preset, settings
        Every backend's accuracy preset and settings (``qpbench.backend(name, preset, **settings)``).
    progress
        :data:`ProgressCallback`.
    render_folder
        Write the summaries and figures at the end (:func:`render`).

    Returns
    -------
    Comparison
        With ``records`` the records of the runs made now, in the order they finished.

    Raises
    ------
    ValueError
        Bad input (before any run), ``out`` holds results of another
        configuration and ``rerun`` is off, or :class:`FolderBusy`.
    KeyboardInterrupt
        Passed on once the workers are stopped; the runs recorded so far are kept.
    """
    if not isinstance(problem, Problem):
        problem = load_problem(problem, formulation=formulation, seed=seed)
    elif formulation:
        problem = problem.with_formulation(formulation)
    names = resolve_backends(backends, preset, settings)
    harness.run_ticks(problem, duration)
    effects.check_plant(problem.settings, plant, str(problem.source))  # [disturbance] needs MuJoCo
    out = Path(out) if out is not None else Path("out") / f"{problem.name}-{problem.formulation}"
    config = config_of(problem, plant, duration, seed, mu_gain, preset, settings)
    results.writable_folder(out).mkdir(parents=True, exist_ok=True)
    with FolderLock(out) as lock:
        previous = out / "config.json"
        if previous.exists() and not rerun and _read_json(previous) != config:
            raise ValueError(f"{out} holds results of another configuration; pass --rerun or another --out")
        results.write_json(previous, config)
        html_report.record_environment(out)
        outcome = Comparison(out=out, config=config)
        todo = []
        for order, name in enumerate(names):
            if not rerun and finished(out, name, config):
                outcome.kept.append(name)
            else:
                todo.append((order, name))
        outcome.ran = [name for _, name in todo]
        job = RunJob(str(problem.source), problem.formulation, plant, duration, seed, mu_gain, str(out), series_every,
                     preset, tuple((settings or {}).items()), tuple(config.items()))
        parts = (False, True) if mu_gain else (False,)
        tasks = [RunTask(order, name, baseline) for order, name in todo for baseline in parts]
        outcome.records = run_tasks(problem, tasks, job, jobs, progress, lock.fd)
        if render_folder:
            rendered = _render(out)
            outcome.summaries, outcome.title, outcome.left_out = rendered.summaries, rendered.title, rendered.left_out
    return outcome


def run_tasks(problem: Problem, tasks: list[RunTask], job: RunJob, jobs: int,
              progress: ProgressCallback | None = None, lock_fd: int | None = None) -> list[dict[str, Any]]:
    """Run ``tasks`` (in ``jobs`` processes, longest first, when there are several); record and return every run.

    In parallel, each worker process (:class:`_Worker`) gets its tasks one at
    a time over a pipe of its own, so no lock is shared between processes.
    Workers ignore SIGINT and SIGTERM: an interrupt is this process's to
    handle.  On any exception here, a ``KeyboardInterrupt`` included, the
    workers are killed at once, the temporary files of the writes they were
    in are removed (:func:`qpbench.results.remove_partial`; the folder is
    locked, so they are theirs) and the exception is passed on.  A worker
    that dies is recorded as the crash of its task and replaced.
    """
    runs, total = _Runs(job, tasks), len(tasks)
    if jobs == 1 or total <= 1:
        for done, task in enumerate(tasks):
            report = None if progress is None else (lambda f, label=task.label, done=done: progress(label, f, done, total))
            runs.add(task, execute(problem, task, job, report))
        return runs.records
    pending = collections.deque(longest_first(tasks, Path(job.out)))
    workers: list[_Worker] = []
    try:
        busy = {}
        for _ in range(min(jobs, total)):
            worker = _Worker(job, lock_fd)
            workers.append(worker)
            busy[worker.conn] = worker.give(pending.popleft())
        done = 0
        while busy:
            for conn in multiprocessing.connection.wait(list(busy)):
                worker = busy.pop(conn)
                task, outcome = worker.take()
                runs.add(task, outcome)
                done += 1
                if progress is not None:
                    progress(task.label, 1.0, done, total)
                if not worker.alive:
                    worker = _Worker(job, lock_fd)
                    workers.append(worker)
                if pending:
                    busy[worker.conn] = worker.give(pending.popleft())
                else:
                    worker.stop()
    except BaseException:
        for worker in workers:
            worker.kill()
        results.remove_partial(Path(job.out))
        raise
    finally:
        for worker in workers:
            worker.join()
    return runs.records


class _Worker:
    """A worker process of :func:`run_tasks`: a task in over its pipe, ``(task, outcome)`` back."""

    def __init__(self, job: RunJob, lock_fd: int | None) -> None:
        context = multiprocessing.get_context("fork")
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_work, args=(job, child, lock_fd), daemon=True)
        self.process.start()
        child.close()
        self.task: RunTask | None = None
        self.alive = True

    def give(self, task: RunTask) -> "_Worker":
        self.task = task
        self.conn.send(task)
        return self

    def take(self) -> tuple[RunTask, dict[str, Any]]:
        """The finished task and its outcome; a dead worker's task as a crash."""
        try:
            return self.conn.recv()
        except (EOFError, OSError):
            self.alive = False
            self.process.join()
            task = self.task
            return task, {"backend": task.name, "failures": None,
                          "error": f"worker process died (exit code {self.process.exitcode})"}

    def stop(self) -> None:
        """No more tasks: the worker exits."""
        self.conn.send(None)

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()

    def join(self) -> None:
        self.process.join()
        self.conn.close()


def _work(job: RunJob, conn: Any, lock_fd: int | None) -> None:
    """A worker's loop: interrupts are the parent's (ignored here), the inherited folder lock is dropped."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if lock_fd is not None:
        os.close(lock_fd)
    while True:
        try:
            task = conn.recv()
        except EOFError:  # the parent is gone
            return
        if task is None:
            return
        conn.send((task, job.execute(task)))


class _Runs:
    """Collects the outcomes of the tasks; a run's file is written once all its tasks are in."""

    def __init__(self, job: RunJob, tasks: list[RunTask]) -> None:
        self.job = job
        self.missing = collections.Counter(task.order for task in tasks)
        self.parts: dict[int, dict[bool, dict[str, Any]]] = collections.defaultdict(dict)
        self.records: list[dict[str, Any]] = []

    def add(self, task: RunTask, outcome: dict[str, Any]) -> None:
        """Keep ``outcome`` (of :func:`execute`); record the run if it was its last task."""
        self.parts[task.order][task.baseline] = outcome
        self.missing[task.order] -= 1
        if self.missing[task.order] == 0:
            self.records.append(self.job.finish(task.order, _combined(self.parts.pop(task.order))))


def execute(problem: Problem, task: RunTask, job: RunJob, progress: Callable[[float], None] | None) -> dict[str, Any]:
    """One task: the run's summary (its series written), or ``{"backend", "mu_baseline"}`` for a baseline.

    An unexpected crash is recorded (``error``), not raised.
    """
    try:
        backend = job.backend(task.name)
        if task.baseline:
            mu = harness.baseline_mu_mean(problem, backend, plant=job.plant, duration=job.duration, progress=progress)
            return {"backend": task.name, "mu_baseline": mu}
        result = harness.run(problem, backend, plant=job.plant, duration=job.duration, seed=job.seed,
                             progress=progress)
    except Exception as exc:  # noqa: BLE001 - recorded so the comparison goes on
        return {"backend": task.name, "error": f"{type(exc).__name__}: {exc}", "failures": None}
    results.write_series(Path(job.out), task.name, results.decimate(result.series, job.series_every))
    return {**result.summary, "backend": task.name}


def _combined(parts: dict[bool, dict[str, Any]]) -> dict[str, Any]:
    """A run's record from its tasks: the summary with ``mu_gain_pct`` from the baseline, or the crash."""
    run, baseline = parts[False], parts.get(True)
    if baseline is None or "error" in run:
        return run
    if "error" in baseline:
        return {**run, "error": f"mu baseline: {baseline['error']}"}
    return harness.with_mu_gain(run, baseline["mu_baseline"])


def longest_first(tasks: list[RunTask], out: Path) -> list[RunTask]:
    """``tasks`` by decreasing expected duration (longest processing time first).

    A run's expected duration (and its baseline's) is ``ticks x tick_us_median``
    of the backend's previous run recorded in ``out`` (the one ``--rerun``
    replaces): measured on this machine for these backends, it needs no
    per-backend figure that goes stale.  Backends without one (never run,
    crashed) go first, in the given order: a long task started last is what
    stretches a parallel comparison.  The sort is stable, so a run and its
    baseline stay together.
    """
    seconds = {task.name: _previous_seconds(out, task.name) for task in tasks}
    return sorted(tasks, key=lambda task: -seconds[task.name])


def _previous_seconds(out: Path, name: str) -> float:
    """``ticks x tick_us_median`` (s) of the run of ``name`` recorded in ``out``; inf if there is none."""
    try:
        summary = _read_json(run_file(out, name))
        return summary["ticks"] * summary["tick_us_median"] * 1e-6
    except (OSError, ValueError, KeyError, TypeError):  # no file, not JSON, a crash record
        return math.inf


def _previous_order(path: Path, default: int) -> int:
    """The ``order`` recorded in the run file ``path``, or ``default`` if there is none."""
    try:
        return int(_read_json(path)["order"])
    except (OSError, ValueError, KeyError, TypeError):
        return default


def _read_json(path: Path) -> Any:
    return json.loads(Path(path).read_text())


def run_file(out: Path, backend: str) -> Path:
    """Where the record of ``backend``'s run is kept in a result folder."""
    return Path(out) / "runs" / f"{results.file_stem(backend)}.json"


def finished(out: Path, name: str, config: dict[str, Any] | None = None) -> bool:
    """Whether ``out`` holds a run of ``name`` that did not crash (and, if given, of configuration ``config``)."""
    try:
        record = _read_json(run_file(out, name))
    except (OSError, ValueError):
        return False
    return "error" not in record and (config is None or record.get("config") == config)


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


def render(out: str | Path) -> Rendered:
    """Write ``summary.{csv,json,md}``, the figures and ``report.html`` of a result folder from ``runs/`` and ``series/``.

    Only runs of the folder's configuration (``config.json``) are summarized;
    the others are named in ``left_out``.  Takes the folder's lock.
    """
    out = Path(out)
    if not (out / "runs").is_dir():
        raise ValueError(f"{out} holds no finished runs (expected {out / 'runs'}/*.json)")
    results.writable_folder(out)
    with FolderLock(out):
        return _render(out)


def _render(out: Path) -> Rendered:
    """:func:`render` under a lock already held."""
    config = _read_json(out / "config.json") if (out / "config.json").exists() else {}
    runs = results.load_runs(out)
    summaries = [{k: v for k, v in s.items() if k != "config"} for s in runs if s.get("config") == config]
    left_out = [s.get("backend", "?") for s in runs if s.get("config") != config]
    if not summaries:
        why = f" ({len(left_out)} of another configuration: {', '.join(left_out)})" if left_out else ""
        raise ValueError(f"{out} holds no finished runs of its configuration{why}")
    title = f"{config.get('problem', out.name)} ({config.get('formulation', '?')}, {config.get('plant', '?')} plant)"
    results.write_summaries(out, summaries, title)
    series = {}
    for summary in summaries:
        path = results.series_path(out, summary["backend"])
        if path.exists():
            series[summary["backend"]] = results.read_series(path)
    if series:
        from qpbench.plots import write_figures  # matplotlib only when there is something to draw

        write_figures(out, series, summaries)
    html_report.write_report(out)
    return Rendered(summaries, title, left_out)


@contextmanager
def interrupts_as_keyboard_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` like Ctrl-C does (so workers are stopped alike)."""

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
