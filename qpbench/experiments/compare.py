"""``qpbench.compare``: several backends in closed loop on one scenario, into one result folder.

:func:`compare` checks everything it can before the first run (the
problem, every backend with its preset and settings, the length of the
runs, that ``out`` can be written), opens the folder (its lock; a folder of
another configuration is refused, naming the key, unless ``rerun``), and runs
every backend not recorded yet (and, with ``mu_gain``, its h0 = 0 run for
``mu_gain_pct``), each run a :class:`~qpbench.experiments.runner.Task` of
:mod:`qpbench.experiments.runner`: in this process, in ``jobs`` worker
processes, or on a Dask ``scheduler``.  Every finished run is recorded with
its configuration and series (``docs/cli.md``); the report renders the
folder (:func:`qpbench.report.folder.render`; ``qpbench.compare`` does both).

Interrupts lose nothing and mix nothing: a ``KeyboardInterrupt`` (Ctrl-C;
the CLI maps SIGTERM to it too) stops the workers at once; every run
recorded before it is kept and the same call resumes; a run is summarized
only if its recorded configuration is the folder's.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpbench.backends.registry import backend as make_backend
from qpbench.backends.registry import registry
from qpbench.experiments import executors, folders, runner
from qpbench.experiments.environment import record_environment
from qpbench.model.problem import Problem

#: ``progress(label, fraction, done, total)``: run ``label`` is ``fraction`` done (0 to 1; about 100
#: calls per run in this process, one call with 1.0 when a run finishes elsewhere), and ``done`` of
#: the comparison's ``total`` tasks are finished.
ProgressCallback = Callable[[str, float, int, int], None]


@dataclass
class Comparison:
    """What :func:`compare` did.

    The folder, its configuration, the backends run and kept, the records.

    ``summaries``, ``title`` and ``left_out`` are the rendered folder's
    (:func:`qpbench.report.folder.render`; empty until it is rendered).
    """

    out: Path
    config: dict[str, Any]
    ran: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)
    summaries: list[dict[str, Any]] = field(default_factory=list)
    title: str = ""
    left_out: list[str] = field(default_factory=list)


def config_of(setup: runner.Setup, name: str, seed: int, mu_gain: bool) -> dict[str, Any]:
    """What a comparison's folder holds results of.

    ``config.json``, and ``config`` of every record.
    """
    return {
        "kind": "compare",
        "problem": name,
        "source": setup.scenario,
        "scenario_sha256": setup.sha256,
        "formulation": setup.formulation,
        "plant": setup.plant,
        "duration_s": setup.duration,
        "seed": seed,
        "mu_gain": mu_gain,
        "preset": setup.preset,
        "settings": dict(setup.settings),
        "budget_us": setup.budget_us,
    }


def resolve_backends(
    names: Sequence[str], preset: str = "default", settings: dict[str, Any] | None = None
) -> list[str]:
    """``names`` as backend names, each created once to check it.

    Aliases resolved, each once, in order.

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
    scheduler: str | None = None,
    series_every: int = 1,
    rerun: bool = False,
    preset: str = "default",
    settings: dict[str, Any] | None = None,
    budget_us: float | None = None,
    progress: ProgressCallback | None = None,
) -> Comparison:
    """Run ``backends`` in closed loop on ``problem`` and record each run in ``out``.

    Parameters
    ----------
    problem
        A scenario name or path, or a loaded :class:`Problem` (whose scenario
        file, formulation and ``seed`` every run loads again: changes made to
        the object in memory are not carried).
    backends
        Backend names or aliases, in table order (each run once).
    out
        The result folder (default ``out/PROBLEM-FORMULATION``).
    plant, formulation, duration, seed
        As for :func:`qpbench.run`.
    mu_gain
        Also run each backend with h0 = 0 (a task of its own) to fill ``mu_gain_pct``.
    jobs, scheduler
        Worker processes (1: every task here, in order), or the address of a
        running Dask scheduler (``tcp://host:8786``) to run the tasks on.
    series_every
        Store every N-th tick of the time series (the summary uses every tick).
    rerun
        Redo runs already finished in ``out`` (and accept a folder of another configuration).
    preset, settings
        Every backend's accuracy preset and settings (``qpbench.backend(name, preset,
        **settings)``).
    budget_us
        The deadline of a tick (µs) for ``deadline_misses`` (the control period by default).
    progress
        :data:`ProgressCallback`.

    Raises
    ------
    ValueError
        Bad input (before any run), ``out`` holds results of another
        configuration and ``rerun`` is off, or
        :class:`~qpbench.experiments.folders.FolderBusy`.
    KeyboardInterrupt
        Passed on once the workers are stopped; the runs recorded so far are kept.
    """
    source = problem.source if isinstance(problem, Problem) else problem
    form = formulation or (problem.formulation if isinstance(problem, Problem) else None)
    setup = runner.make_setup(
        source, form, plant, duration, seed, preset, settings, series_every, budget_us
    )
    names = resolve_backends(backends, preset, settings)
    title = (
        problem.name
        if isinstance(problem, Problem)
        else runner.nominal_problem(setup.scenario, setup.formulation, setup.sha256).name
    )
    out = Path(out) if out is not None else Path("out") / f"{title}-{setup.formulation}"
    folder = folders.ResultFolder(out, config_of(setup, title, seed, mu_gain))
    with (
        folder.open(rerun) as opened,
        executors.executor(
            jobs, scheduler, [opened.lock.fd] if opened.lock.fd is not None else []
        ) as pool,
    ):
        record_environment(out)
        outcome = Comparison(out=out, config=folder.config)
        for name in names:
            (outcome.ran if rerun or not folder.done(name, seed) else outcome.kept).append(name)
        parts = (False, True) if mu_gain else (False,)
        tasks = [runner.Task(name, seed, baseline) for name in outcome.ran for baseline in parts]
        if jobs > 1 or scheduler is not None:
            tasks = runner.longest_first(tasks, out)
        labelled = (
            None
            if progress is None
            else (
                lambda task, fraction, done, total: progress(
                    task.backend if not task.baseline else task.label, fraction, done, total
                )
            )
        )
        order = {name: _previous_order(out, name, seed, index) for index, name in enumerate(names)}
        outcome.records = runner.run(setup, tasks, folder, pool, labelled, order)
    return outcome


def _previous_order(out: Path, name: str, seed: int, default: int) -> int:
    """The table row recorded for ``name``'s run in ``out``, else ``default``.

    Redoing one run keeps its row.
    """
    record = folders.read_record(out, name, seed)
    if record is None:
        return default
    try:
        return int(record["order"])
    except (KeyError, TypeError, ValueError):
        return default


@contextmanager
def interrupts_as_keyboard_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` like Ctrl-C does.

    So workers are stopped alike.
    """

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
