"""What each command does, once its options are parsed.

The library call, then what the terminal shows.

Each function here is a command's body (``qpbench/cli/__init__.py`` parses
the options): every input error it raises is turned into one line and exit
status 2 (:func:`qpbench.cli.options.user_errors`).
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from rich.progress import TaskID
from rich.text import Text

import qpbench
from qpbench.backends.base import parse_settings
from qpbench.cli.options import parse_solvers, user_errors
from qpbench.common import files
from qpbench.experiments.compare import resolve_backends
from qpbench.experiments.runner import check_budget
from qpbench.model.scenario import FORMULATIONS
from qpbench.report import bench_report
from qpbench.report import html as html_report
from qpbench.report import grids
from qpbench.report.folder import render as render_folder
from qpbench.report.run_summary import summary_lines
from qpbench.report.stress_report import write_stress_report
from qpbench.report.terminal import (
    console,
    out_console,
    print_grid,
    print_warnings,
    progress_bar,
    show_diff,
    show_folder,
)
from qpbench.sim.series import run_ticks


@user_errors
def show(problem_name: str, formulation: str | None) -> None:
    formulations = [formulation] if formulation else list(FORMULATIONS)
    columns = []
    for f in formulations:
        problem = qpbench.load_problem(problem_name, formulation=f)
        inst = problem.instance(problem.q0, 0.0)
        columns.append({"n": inst.n, **inst.diagnostics()})
    print_grid(
        grids.show_grid(formulations, columns),
        f"{problem_name}: problem (22) at q0, t = 0, per formulation",
    )


#: ``run --json`` without a file: the summary's JSON on stdout, and no human summary.
STDOUT = Path("-")


@user_errors
def run(
    problem_name: str,
    solver: str,
    plant: str,
    formulation: str | None,
    duration: float | None,
    seed: int,
    preset: str,
    assignments: tuple[str, ...],
    json_file: Path | None,
    budget_us: float | None = None,
) -> None:
    settings = parse_settings(assignments)
    check_budget(budget_us)
    name = resolve_backends(parse_solvers(solver), preset, settings)[0]
    problem = qpbench.load_problem(problem_name, formulation=formulation, seed=seed)
    run_ticks(problem, duration)
    if json_file and json_file != STDOUT:
        files.writable_file(json_file)
    backend = qpbench.backend(name, preset=preset, **settings)
    backend.check_problem(problem)  # before the progress bar, as every input error
    with progress_bar() as bar:
        task = bar.add_task(name, total=1.0)
        result = qpbench.run(
            problem,
            backend,
            plant=plant,
            duration=duration,
            seed=seed,
            progress=lambda f: bar.update(task, completed=f),
            budget_us=budget_us,
        )
    summary = files.json_ready(
        {
            **result.summary,
            "preset": preset,
            "settings": settings,
            "effective_settings": backend.effective_settings(),
        }
    )
    if json_file == STDOUT:
        click.echo(json.dumps(summary, indent=2))
    else:
        if json_file:
            files.write_json(json_file, summary)
        for line in summary_lines(summary, json_file):
            out_console.print(Text(line))
    print_warnings([summary])


@user_errors
def report(directory: Path) -> None:
    """Re-render a result folder from what it stores: bench, sweep, stress suite or compare."""
    if (directory / "aggregate.json").exists():
        bench_report.rewrite_tables(files.writable_folder(directory))
        render_bench(directory)
        return
    if (directory / "sweep.csv").exists():
        from qpbench.report.sweep_report import rewrite_report

        rewrite_report(files.writable_folder(directory))
        console.print(f"results in {directory}/ (report.md, report.html, sweep_*.png)")
        return
    if (directory / "stress.json").exists():
        from qpbench.experiments import floor

        for folder in sorted(p.parent for p in directory.glob(f"*/{floor.SUMMARY_FILE}")):
            floor.write_summary(folder)  # the verdicts and floors by today's rule, from the records
        paths = write_stress_report(files.writable_folder(directory))
        console.print(f"stress suite in {directory}/: {', '.join(p.name for p in paths)}")
        return
    rendered = render_folder(directory)
    show_folder(directory, rendered.summaries, rendered.title, rendered.left_out)


@user_errors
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
    from qpbench.report import diff as diffs
    from qpbench.report.diff_files import write_diff

    values = parse_settings(overrides)
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"--threshold {key}={value!r}: expected a number")
    target = files.writable_folder(out or new / "diff")
    thresholds = diffs.Thresholds(rtol, points, time_factor, values)
    result = diffs.diff(old, new, thresholds)
    show_diff(result, write_diff(result, target), every)
    return result.exit_status


@user_errors
def video(
    problem_name: str,
    solver: str | None,
    solvers: str | None,
    out: Path | None,
    duration: float | None,
    plant: str,
    formulation: str | None,
    fps: int,
    size: str,
) -> None:
    from qpbench.report.scene import RenderingUnavailable
    from qpbench.report.video import make_video, parse_size

    if not (solver or solvers):
        raise ValueError("give --solver NAME or --solvers A,B")
    names = list(dict.fromkeys(parse_solvers(",".join(s for s in (solver, solvers) if s))))
    panel = parse_size(size)
    problem = qpbench.load_problem(problem_name, formulation=formulation)
    run_ticks(problem, duration)
    out = files.writable_file(
        out or Path("out") / f"{problem.name}-{'-'.join(map(files.file_stem, names))}.mp4"
    )
    with progress_bar() as bar:
        rows: dict[str, TaskID] = {}

        def progress(stage: str, fraction: float) -> None:
            if stage not in rows:
                rows[stage] = bar.add_task(stage, total=1.0)
            bar.update(rows[stage], completed=fraction)

        try:
            path = make_video(problem, names, out, duration, plant, fps, panel, progress)
        except RenderingUnavailable as exc:
            raise ValueError(f"off-screen rendering unavailable: {exc}") from None
    console.print(f"video: {path}")


@user_errors
def export_controller(problem_name: str, solver: str, out: Path, formulation: str | None) -> None:
    from qpbench.backends import export

    problem = qpbench.load_problem(problem_name, formulation=formulation)
    written = export.export_controller(problem, files.writable_folder(out), solver)
    make = (out / "Makefile").read_text()
    form = "hierarchy" if solver == "daqp-hqp" else problem.formulation
    lines = [f"{problem.name} ({form}): {', '.join(p.name for p in written)} in {out}/"]
    for key in ("DAQP_INCLUDE", "DAQP_LIB"):
        line = next(line for line in make.splitlines() if line.startswith(f"{key} ?="))
        lines.append(line.replace(" ?= ", "="))
    lines.append(f"build: make -C {out}   (docs/deploy.md)")
    for line in lines:  # paths and make variables to copy: one line each, never wrapped
        out_console.print(line, soft_wrap=True, highlight=False)


def render_bench(out: Path) -> None:
    """The Pareto figure and report.html of an instance-benchmark folder."""
    from qpbench.report.bench_report import write_bench_figures

    write_bench_figures(out)
    console.print(f"results in {out}/, report: {html_report.write_report(out)}")
