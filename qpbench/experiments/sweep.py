"""Monte Carlo sweeps: every (backend, seed) pair one closed-loop run, on ``dask.distributed``.

``qpbench.sweep(problem, backends, seeds, out)`` runs each backend from the
initial state of each seed (:mod:`qpbench.model.initial`), each pair one
:class:`~qpbench.experiments.runner.Task` of the one runner
(:mod:`qpbench.experiments.runner`) on a Dask cluster: a local cluster of
worker processes by default, or an existing cluster given by its scheduler's
address (``docs/sweep.md``).

- **Determinism.** A run's record depends on its backend and seed only (the
  seed alone fixes the start), so a sweep gives the same rows, wall-clock
  timings aside, on any number of workers, and ``qpbench run PROBLEM
  --solver B --seed S`` repeats one.
- **Per-worker cache.** A worker loads and compiles the scenario once
  (:func:`qpbench.experiments.runner.nominal_problem`, keyed by the scenario
  file's digest) and applies each task's seed to it.
- **Failures are rows.** A run that raises is a row with its ``error``; a
  worker that dies mid-task has the task rerun elsewhere by the scheduler (up
  to ``distributed.scheduler.allowed-failures`` times, then the row records
  that its worker died); the sweep goes on.
- **Resume.** Every finished run is one record written atomically by the
  client (:func:`qpbench.experiments.folders.record_path`); a sweep started
  again on the same folder runs only what is missing, and ``DIR/sweep.csv``
  is rebuilt atomically from the records.  A folder of another configuration
  is refused, naming the key that differs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench.common.files import csv_text, write_atomic
from qpbench.experiments import executors, folders, runner
from qpbench.experiments.compare import resolve_backends
from qpbench.experiments.environment import record_environment
from qpbench.model import initial
from qpbench.sim import metrics

#: Row keys that are wall-clock timings: they differ between identical sweeps.
TIMING_KEYS = runner.TIMING_KEYS
#: Keys of a record that are not columns of ``sweep.csv`` (where the run ran; the folder's
#: configuration; the backend's settings in force).
TASK_ONLY_KEYS = ("worker", "config", "effective_settings")
#: ``progress(row, done, total)``: ``(None, 0, total)`` once the cluster is up, then after each run.
SweepProgress = Callable[[dict[str, Any] | None, int, int], None]


@dataclass(frozen=True)
class SweepResult:
    """Outcome of :func:`sweep`: the folder, every row in it, and what this call ran."""

    out: Path
    rows: list[dict[str, Any]]
    ran: int
    kept: int
    config: dict[str, Any]


def config_of(setup: runner.Setup, name: str) -> dict[str, Any]:
    """What a sweep's folder holds results of (``config.json``, and ``config`` of every record)."""
    return {
        "kind": "sweep",
        "problem": name,
        "scenario": setup.scenario,
        "scenario_sha256": setup.sha256,
        "formulation": setup.formulation,
        "plant": setup.plant,
        "duration_s": setup.duration,
        "preset": setup.preset,
        "settings": dict(setup.settings),
    }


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
    progress: SweepProgress | None = None,
) -> SweepResult:
    """Run every (backend, seed) pair of ``backends`` x ``seeds`` as one task.

    Record them in ``out``.

    Parameters
    ----------
    problem
        A scenario name or TOML path.
    backends
        Backend names (``qpbench.registry()``).
    seeds
        A count N (seeds 0 .. N-1) or the seeds themselves (non-negative integers).
    out
        The sweep folder (:mod:`qpbench.experiments.folders`) and ``sweep.csv``;
        ``qpbench.sweep`` also writes its report (:mod:`qpbench.report.sweep_report`).
    workers
        Worker processes of the local cluster (one thread each); the CPU count by default.
    scheduler
        Address of an existing scheduler (``tcp://host:8786``) instead of a local cluster.
    duration, formulation, plant
        As for :func:`qpbench.run`; the scenario's duration and formulation by default.
    preset, settings
        Every backend's accuracy preset and settings, checked here before any task runs.
    progress
        :data:`SweepProgress`, called in the client.

    Raises
    ------
    ValueError
        Bad input (no seed, unknown backend, a folder of another
        configuration, an unreachable scheduler), before any task runs.
    """
    seeds = seed_list(seeds)
    names = resolve_backends(list(backends), preset, settings)
    cluster = executors.DaskCluster(workers, scheduler)  # checks workers and scheduler together
    setup = runner.make_setup(problem, formulation, plant, duration, seeds[0], preset, settings)
    name = runner.nominal_problem(setup.scenario, setup.formulation, setup.sha256).name
    folder = folders.ResultFolder(out, config_of(setup, name))
    folder.check()  # a folder of another configuration: refused before any work
    todo = [
        runner.Task(backend, seed)
        for seed in seeds
        for backend in names
        if not folder.done(backend, seed)
    ]
    ran = 0
    try:
        if todo:
            with cluster, folder.open() as opened:  # the folder is written once the cluster is up
                record_environment(opened.out)
                if progress is not None:
                    progress(None, 0, len(todo))

                def advance(task: runner.Task, fraction: float, done: int, total: int) -> None:
                    if fraction >= 1.0 and progress is not None:
                        progress(opened.record_of(task.backend, task.seed), done, total)

                ran = len(runner.run(setup, todo, opened, cluster, advance))
    finally:
        rows = write_csv(folder) if (folder.out / "config.json").exists() else []
    return SweepResult(
        out=folder.out,
        rows=rows,
        ran=ran,
        kept=len(seeds) * len(names) - len(todo),
        config=folder.config,
    )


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


def read_rows(folder: folders.ResultFolder) -> list[dict[str, Any]]:
    """Every row of the sweep (its records of the folder's configuration), by backend then seed."""
    rows = [
        {"error": None, **{k: v for k, v in r.items() if k != "order"}} for r in folder.records()
    ]
    return sorted(rows, key=lambda row: (row["backend"], row["seed"]))


def columns(rows: list[dict[str, Any]]) -> list[str]:
    """Columns of ``sweep.csv``.

    Identification, start offsets, metrics, other summary keys, error, timings.
    """
    first = [*metrics.ID_KEYS, *initial.START_KEYS, *metrics.METRIC_KEYS]
    last = ["error", *TIMING_KEYS]
    others = [
        k
        for row in rows
        for k in row
        if k not in first and k not in last and k not in TASK_ONLY_KEYS
    ]
    return [k for k in first if k not in TIMING_KEYS] + list(dict.fromkeys(others)) + last


def write_csv(folder: folders.ResultFolder) -> list[dict[str, Any]]:
    """Rebuild ``sweep.csv`` (atomically) from the records; return the rows."""
    rows = read_rows(folder)
    keys = columns(rows)
    table = [{key: row.get(key) for key in keys} for row in rows]
    write_atomic(folder.out / "sweep.csv", csv_text(table) if table else ",".join(keys) + "\n")
    return rows
