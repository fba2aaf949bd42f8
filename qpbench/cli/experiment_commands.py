"""The experiment commands' options: compare, stress, sweep, bench, perf.

Parsing only: each body imports :mod:`qpbench.cli.experiment_actions` and calls it (imported
when a command runs, so that ``--help`` stays light).
:mod:`qpbench.cli` adds these commands to the ``qpbench`` group.
"""

from __future__ import annotations

from pathlib import Path

import click

from qpbench.cli.options import (
    InputError,
    backend_options,
    budget_option,
    duration_option,
    formulation_option,
    jobs_option,
    rerun_option,
    series_every_option,
    plant_option,
    scheduler_option,
    seed_option,
)
from qpbench.experiments import catalog
from qpbench.sim.catalog import STIFF_KP
from qpbench.experiments.default_set import DEFAULT_BACKENDS, MU_GAIN_MODES


@click.command()
@click.argument("problem")
@click.option(
    "--solvers",
    "--backends",
    "solvers",
    default="default",
    show_default=True,
    help=(
        "Comma-separated backend names; default: one per family and the recommended ones ("
        + ", ".join(DEFAULT_BACKENDS)
        + "; those that take the formulation; docs/cli.md); all: every backend."
    ),
)
@plant_option
@formulation_option
@duration_option
@seed_option
@backend_options
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Result folder (default: out/PROBLEM-FORMULATION).",
)
@rerun_option
@click.option(
    "--mu-gain",
    type=click.Choice(MU_GAIN_MODES),
    default=None,
    is_flag=False,
    flag_value="qp",
    show_default="qp",
    help=(
        "The h0 = 0 runs of mu_gain_pct: qp one shared by the exact QP backends (the others "
        "get none), all one per backend, none none."
    ),
)
@click.option("--no-mu-gain", is_flag=True, help="Same as --mu-gain none.")
@jobs_option("Runs in parallel processes (use 1 for the cleanest latency figures).")
@series_every_option(1, "Store every N-th tick of the time series (metrics always use every tick).")
@scheduler_option
@budget_option
def compare(
    problem: str,
    solvers: str,
    plant: str,
    formulation: str | None,
    duration: float | None,
    seed: int,
    preset: str,
    assignments: tuple[str, ...],
    out: Path | None,
    rerun: bool,
    mu_gain: str | None,
    no_mu_gain: bool,
    jobs: int,
    series_every: int,
    scheduler: str | None,
    budget_us: float | None,
) -> None:
    """Run the default backends (or --solvers) on PROBLEM; write tables, series, plots to --out."""
    from qpbench.cli import experiment_actions as actions

    if no_mu_gain and mu_gain not in (None, "none"):
        raise InputError(f"--no-mu-gain contradicts --mu-gain {mu_gain}")
    mu_gain = "none" if no_mu_gain else mu_gain or "qp"
    actions.compare(
        problem,
        solvers,
        plant,
        formulation,
        duration,
        seed,
        out,
        rerun,
        mu_gain,
        jobs,
        series_every,
        preset,
        assignments,
        scheduler,
        budget_us,
    )


@click.command("stress")
@click.option(
    "--solvers",
    "--backends",
    "solvers",
    default="all",
    show_default=True,
    help="Comma-separated backend names, or all.",
)
@click.option(
    "--scenarios",
    default=",".join(catalog.STRESS_SCENARIOS),
    show_default=True,
    help="Comma-separated scenarios of problems/ (or paths).",
)
@click.option(
    "--formulations",
    default=",".join(catalog.STRESS_FORMULATIONS),
    show_default=True,
    help="Comma-separated formulations.",
)
@plant_option
@duration_option
@backend_options
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("out/stress"),
    show_default=True,
    help=(
        "Suite folder: one compare folder per scenario and formulation, and the side-by-side "
        "report."
    ),
)
@rerun_option
@jobs_option("Runs in parallel processes.")
@series_every_option(10, "Store every N-th tick of the time series.")
@click.option(
    "--floor/--no-floor",
    "with_floor",
    default=True,
    show_default=True,
    help="Say whether each unsafe run is the controller's fault or the plant's "
    "(kinematic and stiff counterfactual runs, docs/harness.md 'Plant floors').",
)
@click.option(
    "--floor-stiffness",
    type=click.FloatRange(min=0.0, min_open=True),
    default=STIFF_KP,
    show_default=True,
    help="Joint stiffness (Nm/rad, every joint) of the stiff plant of the floors.",
)
@click.option(
    "--floor-closed-loop",
    is_flag=True,
    help="Also run each unsafe run's controller in closed loop on the stiff plant.",
)
@scheduler_option
def stress_suite(
    solvers: str,
    scenarios: str,
    formulations: str,
    plant: str,
    duration: float | None,
    preset: str,
    assignments: tuple[str, ...],
    out: Path,
    rerun: bool,
    jobs: int,
    series_every: int,
    with_floor: bool,
    floor_stiffness: float,
    floor_closed_loop: bool,
    scheduler: str | None,
) -> None:
    """Compare backends on every stress scenario in every formulation.

    Write stress.md and figures into --out.
    """
    from qpbench.experiments.floor import FloorSettings

    floor_settings = None
    if with_floor:
        floor_settings = FloorSettings(floor_stiffness, closed_loop=floor_closed_loop)
    from qpbench.cli import experiment_actions as actions

    actions.stress_suite(
        solvers,
        scenarios,
        formulations,
        plant,
        duration,
        preset,
        assignments,
        out,
        rerun,
        jobs,
        series_every,
        floor_settings,
        scheduler,
    )


@click.command()
@click.argument("problem")
@click.option("--seeds", type=int, required=True, help="Number of seeded starts (seeds 0 .. N-1).")
@click.option(
    "--solvers",
    "--backends",
    "solvers",
    required=True,
    help="Comma-separated backend names, or all.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Sweep folder (default: out/sweep-PROBLEM); a folder of the same sweep is resumed.",
)
@click.option(
    "--workers",
    type=int,
    default=None,
    help="Local worker processes, one thread each [default: CPU count].",
)
@click.option(
    "--scheduler",
    default=None,
    help="Address of a running Dask scheduler (tcp://host:8786) instead.",
)
@duration_option
@formulation_option
@plant_option
@backend_options
def sweep(
    problem: str,
    seeds: int,
    solvers: str,
    out: Path | None,
    workers: int | None,
    scheduler: str | None,
    duration: float | None,
    formulation: str | None,
    plant: str,
    preset: str,
    assignments: tuple[str, ...],
) -> None:
    """Run every backend from N seeded starts of PROBLEM on a Dask cluster.

    Write sweep.csv and a report.
    """
    from qpbench.cli import experiment_actions as actions

    actions.sweep(
        problem,
        seeds,
        solvers,
        out or Path("out") / f"sweep-{Path(problem).stem}",
        workers,
        scheduler,
        duration,
        formulation,
        plant,
        preset,
        assignments,
    )


#: The commands :mod:`qpbench.cli` adds to its group.
COMMANDS = (compare, stress_suite, sweep)
