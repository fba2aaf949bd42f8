"""Command line: ``qpbench list | show | run | compare | report | diff | bench | perf | sweep``.

See docs/cli.md.

Exit status: 0 when the command did its work, a backend that failed during a
run included (that is data, recorded in the results); 1 for ``qpbench diff``
when a metric regressed beyond its threshold; 2 for bad input (an
unknown problem or backend, a malformed file or option, an output that
cannot be written), with one line ``qpbench: error: ...`` on stderr and
before any work; 130 when interrupted (Ctrl-C or SIGTERM), every finished run
kept.
"""

from __future__ import annotations

import os
from pathlib import Path

import click

import qpbench
from qpbench.cli import actions
from qpbench.cli.options import (
    OneLineGroup,
    backend_options,
    budget_option,
    duration_option,
    formulation_option,
    plant_option,
    scheduler_option,
    seed_option,
)
from qpbench.experiments import stress
from qpbench.experiments.floor import FloorSettings
from qpbench.sim.stiff_plant import STIFF_KP


@click.group(cls=OneLineGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(qpbench.__version__, prog_name="qpbench")
def cli() -> None:
    """Benchmark QP solvers and neural dynamics on the surgical-robot QP (22) of Hu et al."""


@cli.command("list")
def list_command() -> None:
    """Problems, and backends by kind, with availability and the reason."""
    actions.list_problems_and_backends()


@cli.command()
@click.argument("problem")
@formulation_option
def show(problem: str, formulation: str | None) -> None:
    """Dimensions and numerical diagnostics of PROBLEM at its initial state."""
    actions.show(problem, formulation)


@cli.command()
@click.argument("problem")
@click.option("--solver", required=True, help="Backend name (see `qpbench list`).")
@plant_option
@formulation_option
@duration_option
@seed_option
@backend_options
@budget_option
@click.option(
    "--json", "json_file", type=click.Path(path_type=Path), help="Write the summary here."
)
def run(
    problem: str,
    solver: str,
    plant: str,
    formulation: str | None,
    duration: float | None,
    seed: int,
    preset: str,
    assignments: tuple[str, ...],
    budget_us: float | None,
    json_file: Path | None,
) -> None:
    """Simulate PROBLEM in closed loop with one backend and print its summary."""
    actions.run(
        problem, solver, plant, formulation, duration, seed, preset, assignments, json_file,
        budget_us,
    )  # fmt: skip


@cli.command()
@click.argument("problem")
@click.option(
    "--solvers", default="all", show_default=True, help="Comma-separated backend names, or all."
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
@click.option("--rerun", is_flag=True, help="Redo runs already finished in --out.")
@click.option(
    "--mu-gain/--no-mu-gain",
    default=True,
    show_default=True,
    help="Also run each backend with h0 = 0 to compute mu_gain_pct.",
)
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=os.cpu_count() or 1,
    show_default="CPU count",
    help="Runs in parallel processes (use 1 for the cleanest latency figures).",
)
@click.option(
    "--series-every",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Store every N-th tick of the time series (metrics always use every tick).",
)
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
    mu_gain: bool,
    jobs: int,
    series_every: int,
    scheduler: str | None,
    budget_us: float | None,
) -> None:
    """Run every backend on PROBLEM; write tables, time series and plots into --out."""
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


@cli.command("stress")
@click.option(
    "--solvers", default="all", show_default=True, help="Comma-separated backend names, or all."
)
@click.option(
    "--scenarios",
    default=",".join(stress.STRESS_SCENARIOS),
    show_default=True,
    help="Comma-separated scenarios of problems/ (or paths).",
)
@click.option(
    "--formulations",
    default=",".join(stress.STRESS_FORMULATIONS),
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
@click.option("--rerun", is_flag=True, help="Redo runs already finished in --out.")
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=os.cpu_count() or 1,
    show_default="CPU count",
    help="Runs in parallel processes.",
)
@click.option(
    "--series-every",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Store every N-th tick of the time series.",
)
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
    floor_settings = None
    if with_floor:
        floor_settings = FloorSettings(floor_stiffness, closed_loop=floor_closed_loop)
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


@cli.command()
@click.argument("directory", type=click.Path(path_type=Path))
def report(directory: Path) -> None:
    """Re-render the tables, plots, report.html of a compare, bench, sweep or stress folder.

    Nothing is run again: a compare folder from its runs and series, a bench
    folder from bench.csv, a sweep from sweep.csv, a stress suite from the
    summaries of its compare folders.
    """
    actions.report(directory)


@cli.command()
@click.argument("old", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("new", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Folder of diff.md and diff.json (default: NEW/diff).",
)
@click.option(
    "--rtol",
    type=click.FloatRange(min=0.0),
    default=0.10,
    show_default=True,
    help="Errors and counts: regressed when worse by more than this fraction of OLD.",
)
@click.option(
    "--points",
    type=click.FloatRange(min=0.0),
    default=1.0,
    show_default=True,
    help="Shares (%): regressed when worse by more than this many percentage points.",
)
@click.option(
    "--time-factor",
    type=click.FloatRange(min=1.0),
    default=1.5,
    show_default=True,
    help="Timings: regressed when NEW / OLD exceeds this and the folders' own noise.",
)
@click.option(
    "--threshold",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="One metric's threshold in its kind's unit (repeatable), e.g. tip_rms_mm=0.5.",
)
@click.option("--all", "every", is_flag=True, help="Show unchanged metrics too.")
def diff(
    old: Path,
    new: Path,
    out: Path | None,
    rtol: float,
    points: float,
    time_factor: float,
    overrides: tuple[str, ...],
    every: bool,
) -> int:
    """Compare two result folders (compare, stress, sweep, bench); exit 1 where NEW regressed."""
    return actions.diff(old, new, out, rtol, points, time_factor, overrides, every)


@cli.command()
@click.argument("problem")
@click.option("--solver", default=None, help="Backend name (one panel).")
@click.option(
    "--solvers",
    default=None,
    help="Comma-separated backends, side by side (with --solver: after it).",
)
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="An .mp4 or .gif file (default: out/PROBLEM-BACKENDS.mp4).",
)
@duration_option
@plant_option
@formulation_option
@click.option(
    "--fps",
    type=click.IntRange(min=1, max=120),
    default=30,
    show_default=True,
    help="Frames per second.",
)
@click.option(
    "--size", default="640x480", show_default=True, help="Panel size WIDTHxHEIGHT in pixels (even)."
)
def video(
    problem: str,
    solver: str | None,
    solvers: str | None,
    out: Path | None,
    duration: float | None,
    plant: str,
    formulation: str | None,
    fps: int,
    size: str,
) -> None:
    """Render closed-loop runs of PROBLEM with MuJoCo (one panel per backend) into a video."""
    actions.video(problem, solver, solvers, out, duration, plant, formulation, fps, size)


@cli.command()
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
    "--solvers", default="all", show_default=True, help="Comma-separated QP backends, or all."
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
    actions.bench(problem, n_instances, solvers, presets, repeats, seed, out)


@cli.command()
@click.argument("problem")
@click.option(
    "--solvers", default="all", show_default=True, help="Comma-separated backends, or all."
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
def perf(
    problem: str,
    solvers: str,
    ticks: int,
    formulation: str | None,
    preset: str,
    assignments: tuple[str, ...],
    budget_us: float | None,
) -> None:
    """Per-tick time breakdown (model, solve, step, plant) against the naive qpsolvers path."""
    actions.perf(problem, solvers, ticks, formulation, preset, assignments, budget_us)


@cli.command("export-controller")
@click.argument("problem")
@click.option(
    "--solver",
    default="daqp",
    show_default=True,
    help="daqp: the QP of the formulation; daqp-hqp: the strict hierarchy (formulation hierarchy).",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder to write.",
)
@formulation_option
def export_controller(problem: str, solver: str, out: Path, formulation: str | None) -> None:
    """Standalone C controller of PROBLEM for a loop without Python.

    Sources, header, driver, Makefile.
    """
    actions.export_controller(problem, solver, out, formulation)


@cli.command()
@click.argument("problem")
@click.option("--seeds", type=int, required=True, help="Number of seeded starts (seeds 0 .. N-1).")
@click.option("--solvers", required=True, help="Comma-separated backend names, or all.")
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


def main() -> None:
    """Entry point of the ``qpbench`` console script."""
    cli(prog_name="qpbench")
