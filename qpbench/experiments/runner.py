"""One runner for every experiment: what a task is, how it runs, where its record goes.

An experiment (compare, sweep, stress, the floors) is a list of tasks that
share a :class:`Setup` (the scenario file, formulation, plant, duration,
preset, settings; picklable: it travels to worker processes and to Dask),
run by an :class:`Executor`, each finished task recorded atomically in a
:class:`ResultFolder` by the process that started the experiment:

- a :class:`Task` is one closed-loop run (backend, seed) or an h0 = 0 run
  (``baseline``, for ``mu_gain_pct``: :mod:`qpbench.experiments.baselines`);
  :func:`execute` runs one in any process and never raises (a crash is the
  record's ``error``);
- a :class:`~qpbench.experiments.folders.ResultFolder` holds ``config.json`` (what the experiment
is),
  one record per finished task (:func:`qpbench.experiments.folders.record_path`,
  with its configuration) and the series; it refuses a folder of another
  configuration (naming the key that differs), resumes by skipping the
  tasks it holds, and is locked by one process at a time;
- an executor (:mod:`qpbench.experiments.executors`) runs the tasks: this
  process, forked workers, or a Dask cluster.  Interrupts stop the workers at
  once and keep every record written before them.
"""

from __future__ import annotations

import functools
import hashlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench.backends.base import Backend
from qpbench.backends.registry import backend as make_backend
from qpbench.common.files import json_ready, remove_partial
from qpbench.experiments import baselines, folders
from qpbench.experiments.executors import RunProgress, WorkerDied, first_line
from qpbench.experiments.folders import ResultFolder
from qpbench.model import initial
from qpbench.model.sections import check_plant
from qpbench.model.problem import Problem
from qpbench.model.loading import load_nominal, resolve_problem_path
from qpbench.sim import harness
from qpbench.sim.series import run_ticks
from qpbench.sim import metrics
from qpbench.sim.plants import check_plant_name

#: Record keys that are wall-clock timings: they differ between identical runs.
TIMING_KEYS = (*metrics.TIMING_KEYS, "wall_s", "cpu_s")


# ------------------------------------------------------------------ tasks


@dataclass(frozen=True)
class Setup:
    """What every task of one experiment shares; picklable.

    ``scenario`` is a name in ``problems/`` (resolved by each worker in its
    own installation) or an absolute path (readable at the same path on every
    worker); ``sha256`` is the digest of the file the experiment read, which
    each worker checks against its own.  ``duration`` in seconds (the scenario's unless given).
    ``series_every`` N > 0 keeps every N-th tick of a run's series; 0 none.
    ``budget_us`` is the deadline of a tick (µs) for ``deadline_misses``; None: the control
    period.
    """

    scenario: str
    sha256: str
    formulation: str
    plant: str = "dynamic"
    duration: float | None = None
    preset: str = "default"
    settings: tuple[tuple[str, Any], ...] = ()
    series_every: int = 0
    budget_us: float | None = None

    def problem(self, seed: int) -> Problem:
        """The scenario from the initial state of ``seed``.

        The nominal problem is compiled once per process.
        """
        return initial.apply(nominal_problem(self.scenario, self.formulation, self.sha256), seed)

    def backend(self, name: str) -> Backend:
        """Backend ``name`` with the experiment's preset and settings."""
        return make_backend(name, preset=self.preset, **dict(self.settings))


@dataclass(frozen=True)
class Task:
    """One closed-loop run: ``backend`` from the start of ``seed``.

    Or (``baseline``) its h0 = 0 run.
    """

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
    """What :func:`execute` returns.

    The record (a summary, or ``error``) and the series to store, if any.
    """

    record: dict[str, Any]
    series: dict[str, Any] | None = None


def make_setup(
    scenario: str | Path,
    formulation: str | None = None,
    plant: str = "dynamic",
    duration: float | None = None,
    seed: int = 0,
    preset: str = "default",
    settings: dict[str, Any] | None = None,
    series_every: int = 0,
    budget_us: float | None = None,
) -> Setup:
    """Load the scenario here and describe it for the workers.

    Every input error surfaces now, before any task; ``budget_us`` (a tick's deadline, µs)
    must be a finite positive number or None.
    """
    path = resolve_problem_path(scenario)
    nominal = load_nominal(path, formulation)
    initial.apply(nominal, seed)  # the [initial] section's own checks
    run_ticks(nominal, duration)  # a finite duration, and a run small enough to hold (docs/cli.md)
    duration = nominal.duration if duration is None else float(duration)
    check_plant_name(plant)
    check_plant(nominal.sections, plant, str(path))
    check_budget(budget_us)
    shipped = not Path(scenario).exists() and Path(scenario).suffix != ".toml"
    return Setup(
        scenario=str(scenario) if shipped else str(path.resolve()),
        sha256=file_sha256(path),
        formulation=nominal.formulation,
        plant=plant,
        duration=duration,
        preset=preset,
        settings=tuple((settings or {}).items()),
        series_every=series_every,
        budget_us=None if budget_us is None else float(budget_us),
    )


def check_budget(budget_us: float | None) -> None:
    """``ValueError`` naming ``--budget-us`` unless it is None or a finite positive number."""
    if budget_us is not None and not (
        isinstance(budget_us, (int, float)) and math.isfinite(budget_us) and budget_us > 0
    ):
        raise ValueError(f"--budget-us: expected a finite positive number (µs), got {budget_us!r}")


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.lru_cache(maxsize=4)
def nominal_problem(ref: str, formulation: str, sha256: str) -> Problem:
    """The scenario ``ref`` loaded and compiled once per process.

    Checked against the experiment's digest.
    """
    path = resolve_problem_path(ref)
    if file_sha256(path) != sha256:
        raise ValueError(f"{path} here differs from the experiment's scenario file (sha256)")
    return load_nominal(path, formulation)


def execute(setup: Setup, task: Task, progress: RunProgress | None = None) -> Outcome:
    """One task, in any process: the run's record (its summary and start offsets) and its series.

    The record also has the backend's ``effective_settings`` (after the preset and the
    settings, :meth:`~qpbench.backends.base.Backend.effective_settings`).  A baseline's record
    is the run's keys with ``mu_baseline``, ``wall_s`` and ``cpu_s``.  Never raises: a crash is
    the record's ``error``.
    """
    start, cpu = time.perf_counter(), time.process_time()
    record: dict[str, Any] = {
        "problem": None,
        "backend": task.backend,
        "formulation": setup.formulation,
        "plant": setup.plant,
        "duration_s": setup.duration,
        "seed": task.seed,
        "error": None,
    }
    series = None
    try:
        problem = setup.problem(task.seed)
        record["problem"] = problem.name
        backend = setup.backend(task.backend)
        if task.baseline:
            mu = harness.baseline_mu_mean(
                problem, backend, plant=setup.plant, duration=setup.duration, progress=progress
            )
            record = {k: v for k, v in record.items() if k != "error"} | {"mu_baseline": mu}
            record["wall_s"], record["cpu_s"] = _since(start, cpu)
            return Outcome(json_ready(record))
        record.update(initial.start_offsets(problem))
        result = harness.run(
            problem,
            backend,
            plant=setup.plant,
            duration=setup.duration,
            seed=task.seed,
            progress=progress,
            budget_us=setup.budget_us,
        )
        record["effective_settings"] = backend.effective_settings()
        record.update(result.summary)
        record["backend"] = task.backend
        if setup.series_every:
            series = folders.decimate(result.series, setup.series_every)
    except Exception as exc:  # noqa: BLE001 - recorded, the experiment goes on
        record["error"] = f"{type(exc).__name__}: {first_line(exc)}"
    record["wall_s"], record["cpu_s"] = _since(start, cpu)
    record["worker"] = _worker_address()
    if record["error"] is None:
        del record["error"]  # a record has an ``error`` only where the run crashed
    return Outcome(json_ready(record), series)


def _since(start: float, cpu: float) -> tuple[float, float]:
    """Wall and CPU seconds since ``perf_counter()`` was ``start``, ``process_time()`` ``cpu``."""
    return time.perf_counter() - start, time.process_time() - cpu


def _worker_address() -> str | None:
    """The Dask worker running this task, if one is."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):  # called outside a worker (this process, a local pool)
        return None


# ------------------------------------------------------------------ result folders


# ------------------------------------------------------------------ executors


def longest_first(tasks: list[Task], out: Path) -> list[Task]:
    """``tasks`` by decreasing expected duration, for a parallel pool.

    Longest processing time first.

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
    if record is None:
        return math.inf
    try:
        return record["ticks"] * record["tick_us_median"] * 1e-6
    except (KeyError, TypeError):  # a crash record
        return math.inf


def run(
    setup: Setup,
    tasks: list[Task],
    folder: ResultFolder,
    pool: Any,
    progress: Callable[[Task, float, int, int], None] | None = None,
    order: dict[str, int] | None = None,
    joiner: baselines.Joiner | None = None,
) -> list[dict[str, Any]]:
    """Run ``tasks`` with ``pool`` and record each finished one in ``folder``; the records made now.

    ``joiner`` (:class:`~qpbench.experiments.baselines.Joiner`) holds a run until the h0 = 0
    run it takes its ``mu_gain_pct`` from is in (a baseline task, recorded in the folder as it
    finishes, or one finished earlier); without it every run is recorded as it finishes.
    ``progress(task, fraction, done, total)``: per run in this process, and once per finished
    task.  ``order`` gives a record its table row (``order``).  On an exception (an interrupt
    included) the temporary files of unfinished writes are removed; every record written before
    it is kept.
    """
    joiner = joiner or baselines.Joiner({})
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
                outcome = Outcome(
                    {"backend": task.backend, "seed": task.seed, "error": str(outcome)}
                )
            if task.baseline:
                folder.write_baseline(outcome.record)
            ready = joiner.add(
                task.backend, task.seed, task.baseline, outcome.record, outcome.series
            )
            for record, series in ready:
                if order is not None:
                    record["order"] = order.get(record["backend"], len(order))
                written.append(folder.write(record, series))
            if progress is not None:
                progress(task, 1.0, done, total)
    except BaseException:
        remove_partial(folder.out)
        raise
    return written
