"""The timing commands' options: bench (instances of (22) per solver) and perf (per tick).

Parsing only: each body calls :mod:`qpbench.cli.experiment_actions`.
:mod:`qpbench.cli` adds these commands to the ``qpbench`` group.
"""

from __future__ import annotations

from pathlib import Path

import click

from qpbench.cli.options import (
    backend_options,
    budget_option,
    formulation_option,
    seed_option,
)


@click.command()
@click.argument("problem")
@click.option(
    "--instances",
    "n_instances",
    type=click.IntRange(min=3),
    default=200,
    show_default=True,
    help="States collected (each becomes one instance per formulation).",
)
@click.option(
    "--solvers",
    "--backends",
    "solvers",
    default="all",
    show_default=True,
    help="Comma-separated QP backends, or all.",
)
@click.option(
    "--presets",
    "--settings",
    "presets",
    default="default,low,mid,high",
    show_default=True,
    help="Accuracy presets, comma-separated (--settings: the name before 0.9).",
)
@click.option(
    "--repeats",
    type=click.IntRange(min=1),
    default=3,
    show_default=True,
    help="Solves per timing (median).",
)
@seed_option
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Result folder (default: out/bench-PROBLEM).",
)
def bench(
    problem: str,
    n_instances: int,
    solvers: str,
    presets: str,
    repeats: int,
    seed: int,
    out: Path | None,
) -> None:
    """Solve a test set of (22) instances with every QP backend, cold and warm."""
    from qpbench.cli import experiment_actions as actions

    actions.bench(problem, n_instances, solvers, presets, repeats, seed, out)


@click.command()
@click.argument("problem")
@click.option(
    "--solvers",
    "--backends",
    "solvers",
    default="all",
    show_default=True,
    help="Comma-separated backends, or all.",
)
@click.option(
    "--ticks",
    type=click.IntRange(min=10),
    default=2000,
    show_default=True,
    help="Control ticks timed per backend.",
)
@formulation_option
@backend_options
@budget_option
@click.option(
    "--json",
    "json_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the timings here (a list of tables, e.g. results/perf-PROBLEM.json, "
    "what the README's recommendation reads).",
)
def perf(
    problem: str,
    solvers: str,
    ticks: int,
    formulation: str | None,
    preset: str,
    assignments: tuple[str, ...],
    budget_us: float | None,
    json_file: Path | None,
) -> None:
    """Per-tick time breakdown (model, solve, step, plant) against the naive qpsolvers path."""
    from qpbench.cli import experiment_actions as actions

    actions.perf(problem, solvers, ticks, formulation, preset, assignments, budget_us, json_file)


#: The commands :mod:`qpbench.cli` adds to its group.
COMMANDS = (bench, perf)
