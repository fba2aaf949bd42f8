"""Monte Carlo sweeps: every (backend, seed) pair one closed-loop run, on ``dask.distributed``.

``qpbench.sweep(problem, backends, seeds, out)`` runs ``qpbench.run`` for
each backend from the initial state of each seed (:mod:`qpbench.initial`)
as one task of a Dask cluster: a :class:`~distributed.LocalCluster` of
worker processes on this machine by default, or an existing cluster given
by its scheduler's address (``docs/sweep.md``).

- **Determinism.** A task's row depends on its backend and seed only (the
  seed alone fixes the start, nothing depends on task order or placement),
  so a sweep gives the same rows, wall-clock timings aside, on any number
  of workers, and ``qpbench run PROBLEM --solver B --seed S`` repeats one.
- **Per-worker cache.** A worker loads and compiles the scenario once
  (:func:`nominal_problem`, cached per process and keyed by the scenario
  file's digest) and applies each task's seed to it.
- **Failures are rows.** A run that raises is a row with its ``error``; a
  worker that dies mid-task has the task rerun on another worker by the
  scheduler (up to ``distributed.scheduler.allowed-failures`` times, then
  the row records ``KilledWorker``); the sweep goes on.
- **Resume.** Every finished task is one JSON file written atomically by
  the client (``DIR/tasks/<backend>/<seed>.json``); a sweep started again
  on the same folder runs only what is missing, and ``DIR/sweep.csv`` is
  rebuilt atomically from the task files.  A folder holding a sweep of
  another configuration is refused.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench import effects, harness, html_report, initial, results
from qpbench.plant import PLANTS
from qpbench.problem import Problem, load_nominal, resolve_problem_path
from qpbench.registry import backend as make_backend
from qpbench.registry import backends as registry

#: Row keys that are wall-clock timings: they differ between identical sweeps.
TIMING_KEYS = (*harness.TIMING_KEYS, "wall_s", "cpu_s")
#: Keys of a task file that are not columns of ``sweep.csv`` (where the task ran).
TASK_ONLY_KEYS = ("worker",)
#: Seconds to wait for an existing scheduler before giving up.
CONNECT_TIMEOUT_S = 10
#: Keys of ``config.json`` that must match to resume in a folder.
CONFIG_KEYS = ("problem", "scenario_sha256", "formulation", "plant", "duration_s", "preset", "settings")


class ClusterError(RuntimeError):
    """The cluster could not run a task (not the run's failure): the sweep stops, its rows kept."""


@dataclass(frozen=True)
class Scenario:
    """What every task of a sweep shares (picklable: it travels to the workers).

    ``ref`` is a name in ``problems/`` (resolved by each worker in its own
    installation) or an absolute path (readable at the same path on every
    worker); ``sha256`` is the digest of the file the client read, which
    each worker checks against its own.
    """

    name: str
    ref: str
    sha256: str
    formulation: str
    plant: str
    duration: float
    preset: str = "default"
    settings: tuple[tuple[str, Any], ...] = ()  # every backend's settings (qpbench.backend(name, preset, **settings))

    def config(self) -> dict[str, Any]:
        """The folder's ``config.json``."""
        return {"problem": self.name, "scenario": self.ref, "scenario_sha256": self.sha256,
                "formulation": self.formulation, "plant": self.plant, "duration_s": self.duration,
                "preset": self.preset, "settings": dict(self.settings)}


@dataclass(frozen=True)
class SweepResult:
    """Outcome of :func:`sweep`: the folder, every row in it, and what this call ran."""

    out: Path
    rows: list[dict[str, Any]]
    ran: int
    kept: int


def sweep(
    problem: str | Path,
    backends: Iterable[str],
    seeds: int | Iterable[int],
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    duration: float | None = None,
    formulation: str | None = None,
    plant: str = "dynamic",
    preset: str = "default",
    settings: dict[str, Any] | None = None,
    progress: Callable[[dict[str, Any] | None, int, int], None] | None = None,
    report: bool = True,
) -> SweepResult:
    """Run every (backend, seed) pair of ``backends`` x ``seeds`` as one task; write ``out``.

    Parameters
    ----------
    problem
        A scenario name or TOML path.
    backends
        Backend names (``qpbench.backends()``).
    seeds
        A count N (seeds 0 .. N-1) or the seeds themselves (non-negative integers).
    out
        The sweep folder: ``config.json``, ``tasks/``, ``sweep.csv``, and with
        ``report`` ``report.md`` and figures (:mod:`qpbench.sweep_report`).
    workers
        Worker processes of the local cluster (one thread each); the CPU count by default.
    scheduler
        Address of an existing scheduler (``tcp://host:8786``) instead of a local cluster.
    duration, formulation, plant
        As for :func:`qpbench.run`; the scenario's duration and formulation by default.
    preset, settings
        Every backend's accuracy preset and settings, checked here before any task runs.
    progress
        Called in the client with ``(None, 0, total)`` once the cluster is up,
        then after each finished task with ``(row, done, total)``.

    Raises
    ------
    ValueError
        Bad input (no seed, unknown backend, a folder of another
        configuration, an unreachable scheduler), before any task runs.
    """
    seeds, names = seed_list(seeds), list(dict.fromkeys(registry().resolve(name) for name in backends))  # aliases: once
    check_backends(names, preset, settings or {})
    if workers is not None and scheduler is not None:
        raise ValueError("give either workers (a local cluster) or scheduler (an existing one), not both")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    scenario = make_scenario(problem, formulation, plant, duration, seeds[0], preset, settings or {})
    out = Path(out)
    check_folder(out, scenario)
    results.writable_folder(out)
    done = finished(out)
    todo = [(name, seed) for seed in seeds for name in names if (name, seed) not in done]
    ran = 0
    try:
        if todo:
            with dask_client(workers, scheduler) as client:
                results.write_json(out / "config.json", scenario.config())
                html_report.record_environment(out)
                tasks = run_tasks(client, scenario, todo)
                if progress is not None:
                    progress(None, 0, len(todo))
                for row in tasks:
                    write_row(out, row)
                    ran += 1
                    if progress is not None:
                        progress(row, ran, len(todo))
    finally:
        rows = write_csv(out) if (out / "config.json").exists() else []
    if report and rows:
        from qpbench.sweep_report import write_report

        write_report(out, rows, scenario.config())
    return SweepResult(out=out, rows=rows, ran=ran, kept=len(seeds) * len(names) - len(todo))


def seed_list(seeds: int | Iterable[int]) -> list[int]:
    """``range(seeds)`` for a count, else the given seeds; each a distinct non-negative integer."""
    if isinstance(seeds, int):
        if seeds < 1:
            raise ValueError(f"--seeds must be at least 1, got {seeds}")
        return list(range(seeds))
    seeds = [int(s) for s in seeds]
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct non-negative integers, at least one, got {seeds}")
    return seeds


def check_backends(names: list[str], preset: str = "default", settings: dict[str, Any] | None = None) -> None:
    """Raise ``ValueError`` (the registry's or the backend's message) for an empty list, a backend not available
    here, or a preset or setting it refuses: each backend is created once."""
    if not names:
        raise ValueError("no backend given")
    for name in names:
        make_backend(name, preset=preset, **(settings or {}))


def make_scenario(problem: str | Path, formulation: str | None, plant: str, duration: float | None,
                  seed: int, preset: str = "default", settings: dict[str, Any] | None = None) -> Scenario:
    """Load the scenario here (every input error surfaces now) and describe it for the workers."""
    path = resolve_problem_path(problem)
    nominal = load_nominal(path, formulation)
    initial.apply(nominal, seed)  # the [initial] section's own checks
    harness.run_ticks(nominal, duration)  # a finite duration, and a run small enough to hold (docs/cli.md)
    duration = nominal.duration if duration is None else float(duration)
    if plant not in PLANTS:
        raise ValueError(f"unknown plant {plant!r}; choose {', '.join(PLANTS)}")
    effects.check_plant(nominal.settings, plant, str(path))
    shipped = not Path(problem).exists() and Path(problem).suffix != ".toml"
    return Scenario(name=nominal.name, ref=str(problem) if shipped else str(path.resolve()), sha256=file_sha256(path),
                    formulation=nominal.formulation, plant=plant, duration=duration, preset=preset,
                    settings=tuple((settings or {}).items()))


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_folder(out: Path, scenario: Scenario) -> None:
    """Refuse a folder whose ``config.json`` is of another configuration (:data:`CONFIG_KEYS`)."""
    path = out / "config.json"
    if not path.exists():
        if out.exists() and any(out.iterdir()):
            raise ValueError(f"{out} is not empty and holds no sweep (no config.json); use another --out")
        return
    try:
        previous = json.loads(path.read_text())
    except ValueError:
        raise ValueError(f"{path}: not valid JSON; use another --out") from None
    new = results.json_ready(scenario.config())
    for key in CONFIG_KEYS:
        if previous.get(key) != new[key]:
            raise ValueError(f"{out} holds a sweep of another configuration ({key}: {previous.get(key)!r} there, "
                             f"{new[key]!r} now); use another --out")


@contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A ``distributed.Client``: of a new local cluster of ``workers`` processes, or of ``scheduler``."""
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
        warnings.filterwarnings("ignore", message="Port .* is already in use")  # a second sweep here: harmless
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


def run_tasks(client: Any, scenario: Scenario, tasks: list[tuple[str, int]]) -> Iterator[dict[str, Any]]:
    """Submit ``tasks`` (backend, seed) to ``client``; yield each row as it finishes.

    A task whose workers all died under it (``allowed-failures`` times:
    ``KilledWorker``) yields a row with that ``error``.  Any other error of a
    future (a worker that cannot unpickle the task, a lost scheduler) is not
    the run's and is raised.  Unfinished tasks are cancelled when the
    generator is closed.
    """
    from distributed import KilledWorker, as_completed

    futures = {client.submit(run_task, scenario, name, seed, key=task_key(scenario, name, seed), pure=False):
               (name, seed) for name, seed in tasks}
    try:
        for future in as_completed(futures):
            name, seed = futures.pop(future)
            try:
                yield future.result()
            except KilledWorker as exc:
                yield error_row(scenario, name, seed, exc)
            except Exception as exc:  # noqa: BLE001 - raised again, as the cluster's
                raise ClusterError(f"the cluster failed to run {name} seed {seed}: "
                                   f"{type(exc).__name__}: {_first_line(exc)}") from exc
            future.release()
    finally:
        client.cancel(list(futures))


def task_key(scenario: Scenario, backend: str, seed: int) -> str:
    """The Dask key of a task: the same for the same scenario, backend and seed."""
    setup = hashlib.sha256(json.dumps([scenario.plant, scenario.duration, scenario.preset, dict(scenario.settings)],
                                      sort_keys=True, default=str).encode()).hexdigest()[:8]
    return f"qpbench-sweep-{scenario.sha256[:12]}-{scenario.formulation}-{setup}-{results.file_stem(backend)}-{seed}"


def run_task(scenario: Scenario, backend: str, seed: int) -> dict[str, Any]:
    """One run in a worker: the row of (backend, seed); never raises (an exception is the row's ``error``)."""
    start, cpu = time.perf_counter(), time.process_time()
    row: dict[str, Any] = error_row(scenario, backend, seed, None)
    try:
        problem = initial.apply(nominal_problem(scenario.ref, scenario.formulation, scenario.sha256), seed)
        row.update(initial.start_offsets(problem))
        made = make_backend(backend, preset=scenario.preset, **dict(scenario.settings))
        summary = harness.run(problem, made, plant=scenario.plant, duration=scenario.duration, seed=seed).summary
        row.update(summary)
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        row["error"] = f"{type(exc).__name__}: {_first_line(exc)}"
    row["wall_s"], row["cpu_s"] = time.perf_counter() - start, time.process_time() - cpu
    row["worker"] = _worker_address()
    return results.json_ready(row)


@functools.lru_cache(maxsize=4)
def nominal_problem(ref: str, formulation: str, sha256: str) -> Problem:
    """The scenario ``ref`` loaded and compiled once per worker process, checked against the client's digest."""
    path = resolve_problem_path(ref)
    if file_sha256(path) != sha256:
        raise ValueError(f"{path} on this worker differs from the client's scenario file (sha256)")
    return load_nominal(path, formulation)


def error_row(scenario: Scenario, backend: str, seed: int, exc: BaseException | None) -> dict[str, Any]:
    """The identification of a row, with ``error`` describing ``exc`` (None: no error)."""
    error = None if exc is None else f"{type(exc).__name__}: {_first_line(exc)}"
    return {"problem": scenario.name, "backend": backend, "formulation": scenario.formulation, "plant": scenario.plant,
            "duration_s": scenario.duration, "seed": seed, "error": error}


def task_path(out: Path, backend: str, seed: int) -> Path:
    """Where the row of (backend, seed) is kept."""
    return out / "tasks" / results.file_stem(backend) / f"{seed}.json"


def write_row(out: Path, row: dict[str, Any]) -> None:
    """Keep a finished task's row (atomically: a killed sweep never leaves half a row)."""
    results.write_json(task_path(out, row["backend"], row["seed"]), row)


def read_rows(out: Path) -> list[dict[str, Any]]:
    """Every row kept in ``out/tasks``, by backend then seed."""
    rows = [json.loads(p.read_text()) for p in sorted((out / "tasks").glob("*/*.json"))]
    return sorted(rows, key=lambda row: (row["backend"], row["seed"]))


def finished(out: Path) -> set[tuple[str, int]]:
    """The (backend, seed) pairs kept in ``out``."""
    return {(row["backend"], row["seed"]) for row in read_rows(out)}


def columns(rows: list[dict[str, Any]]) -> list[str]:
    """Columns of ``sweep.csv``: identification, start offsets, metrics, other summary keys, error, timings."""
    first = [*harness.ID_KEYS, *initial.START_KEYS, *harness.METRIC_KEYS]
    last = ["error", *TIMING_KEYS]
    others = [k for row in rows for k in row if k not in first and k not in last and k not in TASK_ONLY_KEYS]
    return [k for k in first if k not in TIMING_KEYS] + list(dict.fromkeys(others)) + last


def write_csv(out: Path) -> list[dict[str, Any]]:
    """Rebuild ``out/sweep.csv`` (atomically) from the task files; return the rows."""
    rows = read_rows(out)
    keys = columns(rows)
    table = [{key: row.get(key) for key in keys} for row in rows]
    results.write_atomic(out / "sweep.csv", results.summary_csv(table) if table else ",".join(keys) + "\n")
    return rows


def _worker_address() -> str | None:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):  # called outside a worker (a plain loop, a test)
        return None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__

