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

import signal
from pathlib import Path

import click

import qpbench
from qpbench.cli import experiment_commands, timing_commands
from qpbench.cli.options import (
    OneLineGroup,
    backend_options,
    budget_option,
    duration_option,
    formulation_option,
    plant_option,
    seed_option,
)


@click.group(cls=OneLineGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(qpbench.__version__, prog_name="qpbench")
def cli() -> None:
    """Benchmark QP solvers and neural dynamics on the surgical-robot QP (22) of Hu et al."""


@cli.command("list")
def list_command() -> None:
    """Problems, and backends by kind, with availability and the reason."""
    from qpbench.cli import listing

    listing.list_problems_and_backends()


@cli.command()
@click.argument("problem")
@formulation_option
def show(problem: str, formulation: str | None) -> None:
    """Dimensions and numerical diagnostics of PROBLEM at its initial state."""
    from qpbench.cli import actions

    actions.show(problem, formulation)


@cli.command()
@click.argument("problem")
@click.option(
    "--solver", "--backend", "solver", required=True, help="Backend name (see `qpbench list`)."
)
@plant_option
@formulation_option
@duration_option
@seed_option
@backend_options
@budget_option
@click.option(
    "--json",
    "json_file",
    type=click.Path(path_type=Path),
    is_flag=False,
    flag_value="-",
    default=None,
    help="Every key of the summary as JSON: written to FILE, or on stdout for --json alone "
    "(last, or before another option) or --json -.",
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
    from qpbench.cli import actions

    actions.run(
        problem, solver, plant, formulation, duration, seed, preset, assignments, json_file,
        budget_us,
    )  # fmt: skip


@cli.command()
@click.argument("directory", type=click.Path(path_type=Path))
def report(directory: Path) -> None:
    """Re-render the tables, plots, report.html of a compare, bench, sweep or stress folder.

    Nothing is run again: a compare folder from its runs and series, a bench
    folder from bench.csv, a sweep from sweep.csv, a stress suite from the
    summaries of its compare folders.
    """
    from qpbench.cli import actions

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
    from qpbench.cli import actions

    return actions.diff(old, new, out, rtol, points, time_factor, overrides, every)


@cli.command()
@click.argument("problem")
@click.option("--solver", "--backend", "solver", default=None, help="Backend name (one panel).")
@click.option(
    "--solvers",
    "--backends",
    "solvers",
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
    from qpbench.cli import actions

    actions.video(problem, solver, solvers, out, duration, plant, formulation, fps, size)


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
    from qpbench.cli import actions

    actions.export_controller(problem, solver, out, formulation)


for _command in (*experiment_commands.COMMANDS, *timing_commands.COMMANDS):
    cli.add_command(_command)


def main() -> None:
    """Entry point of the ``qpbench`` console script.

    Ctrl-C raises KeyboardInterrupt however the command was launched: a
    background job of a non-interactive shell inherits SIGINT ignored, and
    Python then leaves it so (issue 24).
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)
    cli(prog_name="qpbench")
