"""``qpbench.compare``: several backends in closed loop on one scenario, into one result folder.

:func:`compare` checks everything it can before the first run (the
problem, every backend with its preset and settings, the length of the
runs, that ``out`` can be written), opens the folder (its lock; a folder of
another configuration is refused, naming the key, unless ``rerun``), and runs
every backend not recorded yet (and the h0 = 0 runs of ``mu_gain_pct`` that
``mu_gain`` asks for, :mod:`qpbench.experiments.baselines`: by default one
shared by the exact QP backends), each run a :class:`~qpbench.experiments.runner.Task` of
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
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpbench.backends.registry import backend as make_backend
from qpbench.backends.registry import registry
from qpbench.experiments import baselines, executors, folders, runner
from qpbench.experiments.default_set import DEFAULT_BACKENDS, default_backends, mu_gain_mode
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


def config_of(
    setup: runner.Setup, name: str, seed: int, mu_gain: str, shared: str | None = None
) -> dict[str, Any]:
    """What a comparison's folder holds results of.

    ``config.json``, and ``config`` of every record; ``mu_gain`` is the mode
    (:data:`~qpbench.experiments.default_set.MU_GAIN_MODES`), ``mu_baseline_backend`` the
    backend of mode ``qp``'s shared h0 = 0 run (None in the other modes).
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
        "mu_baseline_backend": shared if mu_gain == "qp" else None,
        "preset": setup.preset,
        "settings": dict(setup.settings),
        "budget_us": setup.budget_us,
    }


def resolve_backends(
    names: Sequence[str] | str, preset: str = "default", settings: dict[str, Any] | None = None
) -> list[str]:
    """``names`` as backend names, each created once to check it.

    Aliases resolved, each once, in order; ``"default"`` stands for the default set
    (:data:`~qpbench.experiments.default_set.DEFAULT_BACKENDS`, as
    :func:`~qpbench.experiments.default_set.default_backends` keeps it), ``"all"`` for every
    available backend.

    Raises ``ValueError`` for an unknown or unavailable backend, a bad preset,
    an unknown setting or solver option: before any run starts.
    """
    if isinstance(names, str):
        names = _named_set(names)
    resolved = list(dict.fromkeys(registry().resolve(name) for name in names))
    if not resolved:
        raise ValueError("no backend to compare")
    for name in resolved:
        make_backend(name, preset=preset, **(settings or {}))
    return resolved


def _named_set(name: str) -> list[str]:
    """The backends of set ``name``: ``default`` (every formulation's takers) or ``all``."""
    if name == "all":
        return registry().names()
    if name == "default":
        return [n for n in DEFAULT_BACKENDS if n in registry().names()]
    raise ValueError(f"unknown backend set {name!r}: default, all, or a list of backend names")


def compare(
    problem: str | Path | Problem,
    backends: Sequence[str] | str = "default",
    out: str | Path | None = None,
    *,
    plant: str = "dynamic",
    formulation: str | None = None,
    duration: float | None = None,
    seed: int = 0,
    mu_gain: str | bool = "qp",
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
        Backend names or aliases, in table order (each run once); ``"default"``: the default
        set that takes the formulation (:func:`~qpbench.experiments.default_set.default_backends`),
        ``"all"``: every available backend.
    out
        The result folder (default ``out/PROBLEM-FORMULATION``).
    plant, formulation, duration, seed
        As for :func:`qpbench.run`.
    mu_gain
        Which h0 = 0 runs (tasks of their own) fill ``mu_gain_pct``
        (:mod:`qpbench.experiments.baselines`): ``"qp"`` one shared by the exact QP backends,
        ``"all"`` one per backend, ``"none"`` none (True: ``"all"``, False: ``"none"``).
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
    mode = mu_gain_mode(mu_gain)
    if backends == "default":
        backends = default_backends(setup.formulation)[0]
    names = resolve_backends(backends, preset, settings)
    shared = baselines.shared_backend(names) if mode == "qp" else None
    if shared is not None:
        resolve_backends([shared], preset, settings)
    title = (
        problem.name
        if isinstance(problem, Problem)
        else runner.nominal_problem(setup.scenario, setup.formulation, setup.sha256).name
    )
    out = Path(out) if out is not None else Path("out") / f"{title}-{setup.formulation}"
    folder = folders.ResultFolder(out, config_of(setup, title, seed, mode, shared))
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
        references = baselines.references(outcome.ran, mode, shared)
        needed = [name for name in references.values() if name is not None]
        known = {} if rerun else _finished_baselines(folder, needed, seed)
        tasks = _tasks(outcome.ran, seed, references, known)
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
        joiner = baselines.Joiner(references, known)
        outcome.records = runner.run(setup, tasks, folder, pool, labelled, order, joiner)
    return outcome


def _finished_baselines(
    folder: folders.ResultFolder, names: Iterable[str], seed: int
) -> dict[baselines.Key, dict[str, Any]]:
    """The h0 = 0 runs of ``names`` from ``seed`` that ``folder`` holds, by key."""
    found = {(name, seed): folder.baseline(name, seed) for name in dict.fromkeys(names)}
    return {key: record for key, record in found.items() if record is not None}


def _tasks(
    names: Sequence[str],
    seed: int,
    references: dict[str, str | None],
    known: dict[baselines.Key, dict[str, Any]],
) -> list[runner.Task]:
    """Each backend's run, each followed by the h0 = 0 run it takes first (unless ``known``)."""
    tasks, planned = [], set(known)
    for name in names:
        tasks.append(runner.Task(name, seed))
        reference = references.get(name)
        if reference is not None and (reference, seed) not in planned:
            planned.add((reference, seed))
            tasks.append(runner.Task(reference, seed, baseline=True))
    return tasks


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
