"""Command line: ``qpbench list | show | run | compare | report | bench | perf | sweep`` (docs/cli.md).

Exit status: 0 when the command did its work, a backend that failed during a
run included (that is data, recorded in the results); 2 for bad input (an
unknown problem or backend, a malformed file or option, an output that
cannot be written), with one line ``qpbench: error: ...`` on stderr and
before any work; 130 when interrupted (Ctrl-C or SIGTERM), every finished run
kept.
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

import qpbench
from qpbench.report import html as html_report
from qpbench.common import files
from qpbench.experiments.environment import record_environment
from qpbench.report import tables
from qpbench.experiments import stress
from qpbench.backends.base import KINDS, PRESETS, parse_settings
from qpbench import api
from qpbench.experiments.compare import interrupts_as_keyboard_interrupt, resolve_backends
from qpbench.report.folder import render as render_folder
from qpbench.report.stress_report import write_stress_report
from qpbench.experiments.floor import FloorSettings
from qpbench.sim.harness import run_ticks
from qpbench.sim.plants import PLANTS
from qpbench.sim.stiff_plant import STIFF_KP
from qpbench.model.problem import check_formulation
from qpbench.sim.safety import warning_label, warnings_of
from qpbench.model.scenario import FORMULATIONS, FORMULATIONS_OF_22, ScenarioError

console = Console(stderr=True, soft_wrap=True)  # messages are lines: never wrapped
out_console = Console(width=None if sys.stdout.isatty() else 200)
#: Exit status of an interrupted command (128 + SIGINT, as a shell reports it).
INTERRUPTED = 130


class InputError(click.ClickException):
    """A user error: one line on stderr, exit status 2."""

    exit_code = 2

    def show(self, file: Any = None) -> None:
        click.echo(f"qpbench: error: {self.message}", err=True)


class OneLineGroup(click.Group):
    """A group whose usage errors (click's own) are one line, like every other error, and exit 2."""

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        try:
            value = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.UsageError as exc:
            hint = f" (see {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
            error = InputError(f"{exc.format_message()}{hint}".replace("\n", " "))
            if not standalone_mode:
                raise error from None
            error.show()
            sys.exit(error.exit_code)
        except click.ClickException as exc:
            if not standalone_mode:
                raise
            exc.show()
            sys.exit(exc.exit_code)
        except (click.Abort, KeyboardInterrupt):
            if not standalone_mode:
                raise
            click.echo("qpbench: interrupted", err=True)
            sys.exit(INTERRUPTED)
        if standalone_mode:
            sys.exit(value if isinstance(value, int) else 0)
        return value


def user_errors(command: Callable) -> Callable:
    """Turn the library's input errors into :class:`InputError` (no traceback)."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except (ScenarioError, ValueError, FileNotFoundError, json.JSONDecodeError) as exc:
            raise InputError(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None

    return wrapper


class Duration(click.ParamType):
    """Seconds: a finite positive number (the run's size is checked against the problem later)."""

    name = "seconds"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        try:
            seconds = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number of seconds", param, ctx)
        if not (math.isfinite(seconds) and seconds > 0):
            self.fail(f"{value!r} is not a finite positive number of seconds", param, ctx)
        return seconds


def progress_bar() -> Progress:
    """The progress bar used by every long command."""
    return Progress(
        TextColumn("{task.description:<28}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=False,
    )


formulation_option = click.option(
    "--formulation", type=click.Choice(FORMULATIONS), default=None, help="Override the scenario's formulation."
)
plant_option = click.option(
    "--plant", type=click.Choice(list(PLANTS)), default="dynamic", show_default=True,
    help="MuJoCo dynamics (Table I joint gains), q integrated exactly from qdot, or MuJoCo with "
         "stiff joints.",
)
duration_option = click.option("--duration", type=Duration(), default=None,
                               help="Seconds to simulate (default: the scenario's).")
seed_option = click.option("--seed", type=int, default=0, show_default=True, help="Seed of random initial states.")


def backend_options(command: Callable) -> Callable:
    """``--preset`` and ``--set KEY=VALUE`` (repeatable): every backend's accuracy preset and settings."""
    command = click.option("--set", "assignments", multiple=True, metavar="KEY=VALUE",
                           help="A backend setting (repeatable; VALUE as TOML: 5, 1e-6, true, text), "
                                "options.NAME=VALUE for a native solver option.")(command)
    return click.option("--preset", type=click.Choice(list(PRESETS)), default="default", show_default=True,
                        help="Accuracy preset of every backend.")(command)


def scheduler_option(command: Callable) -> Callable:
    """``--scheduler ADDRESS``: run the tasks on a running Dask scheduler instead of local processes."""
    return click.option("--scheduler", default=None,
                        help="Address of a running Dask scheduler (tcp://host:8786) to run the runs on.")(command)


@click.group(cls=OneLineGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(qpbench.__version__, prog_name="qpbench")
def cli() -> None:
    """Benchmark QP solvers and neural dynamics on the surgical-robot QP (22) of Hu et al."""


@cli.command("list")
def list_command() -> None:
    """Problems, and backends by kind, with availability and the reason."""
    user_errors(_list)()


def _list() -> None:
    table = Table(title="problems")
    table.add_column("name")
    table.add_column("description")
    for name in qpbench.list_problems():
        try:
            problem = qpbench.load_problem(name)
            table.add_row(name, problem.sections.description)
        except ScenarioError as exc:
            table.add_row(name, f"[red]invalid: {exc}[/red]")
    out_console.print(table)
    registry = qpbench.registry()
    aliases: dict[str, list[str]] = {}
    for alias, target in registry.aliases.items():
        aliases.setdefault(target, []).append(alias)
    groups: dict[str, list[str]] = {kind: [] for kind in KINDS}
    for name, factory in registry.available.items():
        groups.setdefault(getattr(factory, "kind", "other"), []).append(name)
    table = Table(title="backends")
    for column in ("kind", "name", "also"):
        table.add_column(column)
    for kind, names in groups.items():
        for i, name in enumerate(names):
            table.add_row(KINDS.get(kind, kind) if i == 0 else "", name, ", ".join(aliases.get(name, [])),
                          end_section=i == len(names) - 1)
    out_console.print(table)
    if registry.unavailable:
        table = Table(title="backends unavailable here")
        for column in ("name", "reason"):
            table.add_column(column)
        for name, reason in registry.unavailable.items():
            table.add_row(name, f"[red]{reason}[/red]")
        out_console.print(table)


@cli.command()
@click.argument("problem")
@formulation_option
def show(problem: str, formulation: str | None) -> None:
    """Dimensions and numerical diagnostics of PROBLEM at its initial state."""
    _show(problem, formulation)


@user_errors
def _show(problem_name: str, formulation: str | None) -> None:
    formulations = [formulation] if formulation else list(FORMULATIONS)
    table = Table(title=f"{problem_name}: problem (22) at q0, t = 0")
    for column in ("formulation", "x", "rows A", "rank A", "consistent", "LS residual", "min eig P", "cond W", "mu", "|E_rcm| [mm]"):
        table.add_column(Text(column), justify="right")  # Text: "[mm]" is no markup
    for f in formulations:
        problem = qpbench.load_problem(problem_name, formulation=f)
        inst = problem.instance(problem.q0, 0.0)
        d = inst.diagnostics()
        table.add_row(
            f, str(inst.n), str(d["rows_A"]), str(d["rank_A"]), str(d["consistent"]), f"{d['eq_residual']:.1e}",
            f"{d['min_eig_P']:.3g}", f"{d['cond_W']:.2e}", f"{d['mu']:.4f}", f"{d['rcm_error_mm']:.2e}",
        )
    out_console.print(table)


def parse_solvers(spec: str) -> list[str]:
    """``all`` or a comma-separated list of backend names or aliases: backend names, each once, each checked."""
    registry = qpbench.registry()
    if spec == "all":
        return registry.names()
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise ValueError("--solvers is empty")
    return list(dict.fromkeys(registry.resolve(name) for name in names))


@cli.command()
@click.argument("problem")
@click.option("--solver", required=True, help="Backend name (see `qpbench list`).")
@plant_option
@formulation_option
@duration_option
@seed_option
@backend_options
@click.option("--json", "json_file", type=click.Path(path_type=Path), help="Write the summary here.")
def run(problem: str, solver: str, plant: str, formulation: str | None, duration: float | None, seed: int,
        preset: str, assignments: tuple[str, ...], json_file: Path | None) -> None:
    """Simulate PROBLEM in closed loop with one backend and print its summary."""
    _run(problem, solver, plant, formulation, duration, seed, preset, assignments, json_file)


@user_errors
def _run(problem_name: str, solver: str, plant: str, formulation: str | None, duration: float | None, seed: int,
         preset: str, assignments: tuple[str, ...], json_file: Path | None) -> None:
    settings = parse_settings(assignments)
    name = resolve_backends(parse_solvers(solver), preset, settings)[0]
    problem = qpbench.load_problem(problem_name, formulation=formulation, seed=seed)
    run_ticks(problem, duration)
    if json_file:
        files.writable_file(json_file)
    backend = qpbench.backend(name, preset=preset, **settings)
    with progress_bar() as bar:
        task = bar.add_task(name, total=1.0)
        result = qpbench.run(problem, backend, plant=plant, duration=duration, seed=seed,
                             progress=lambda f: bar.update(task, completed=f))
    summary = files.json_ready({**result.summary, "preset": preset, "settings": settings})
    if json_file:
        files.write_json(json_file, summary)
    out_console.print_json(json.dumps(summary))
    print_warnings([summary])


@cli.command()
@click.argument("problem")
@click.option("--solvers", default="all", show_default=True, help="Comma-separated backend names, or all.")
@plant_option
@formulation_option
@duration_option
@seed_option
@backend_options
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Result folder (default: out/PROBLEM-FORMULATION).")
@click.option("--rerun", is_flag=True, help="Redo runs already finished in --out.")
@click.option("--mu-gain/--no-mu-gain", default=True, show_default=True,
              help="Also run each backend with h0 = 0 to compute mu_gain_pct.")
@click.option("--jobs", type=click.IntRange(min=1), default=os.cpu_count() or 1, show_default="CPU count",
              help="Runs in parallel processes (use 1 for the cleanest latency figures).")
@click.option("--series-every", type=click.IntRange(min=1), default=1, show_default=True,
              help="Store every N-th tick of the time series (metrics always use every tick).")
@scheduler_option
def compare(problem: str, solvers: str, plant: str, formulation: str | None, duration: float | None, seed: int,
            preset: str, assignments: tuple[str, ...], out: Path | None, rerun: bool, mu_gain: bool, jobs: int,
            series_every: int, scheduler: str | None) -> None:
    """Run every backend on PROBLEM; write tables, time series and plots into --out."""
    _compare(problem, solvers, plant, formulation, duration, seed, out, rerun, mu_gain, jobs, series_every, preset,
             assignments, scheduler)


@user_errors
def _compare(problem_name: str, solvers: str, plant: str, formulation: str | None, duration: float | None,
             seed: int, out: Path | None, rerun: bool, mu_gain: bool, jobs: int = 1, series_every: int = 1,
             preset: str = "default", assignments: tuple[str, ...] = (), scheduler: str | None = None) -> None:
    settings = parse_settings(assignments)
    names = parse_solvers(solvers)
    problem = qpbench.load_problem(problem_name, formulation=formulation, seed=seed)
    target = out or Path("out") / f"{problem.name}-{problem.formulation}"
    bar = progress_bar()  # started by the first progress report: an input error prints only its line
    try:
        with interrupts_as_keyboard_interrupt():
            outcome = api.compare(problem, names, target, plant=plant, duration=duration, seed=seed,
                                  mu_gain=mu_gain, jobs=jobs, scheduler=scheduler, series_every=series_every,
                                  rerun=rerun, preset=preset, settings=settings,
                                  progress=_comparison_progress(bar, parallel=jobs > 1 or scheduler is not None))
    except KeyboardInterrupt:
        stop(bar)
        kept = len(list(target.glob("runs/*/*.json")))
        console.print(f"qpbench: interrupted; {kept} finished runs are kept in {target}/: the same command resumes")
        sys.exit(INTERRUPTED)
    finally:
        stop(bar)
    for name in outcome.kept:
        console.print(f"{name}: finished earlier, kept (use --rerun to redo)")
    show_folder(outcome.out, outcome.summaries, outcome.title, outcome.left_out)


@cli.command("stress")
@click.option("--solvers", default="all", show_default=True, help="Comma-separated backend names, or all.")
@click.option("--scenarios", default=",".join(stress.STRESS_SCENARIOS), show_default=True,
              help="Comma-separated scenarios of problems/ (or paths).")
@click.option("--formulations", default=",".join(stress.STRESS_FORMULATIONS), show_default=True,
              help="Comma-separated formulations.")
@plant_option
@duration_option
@backend_options
@click.option("--out", type=click.Path(path_type=Path), default=Path("out/stress"), show_default=True,
              help="Suite folder: one compare folder per scenario and formulation, and the side-by-side report.")
@click.option("--rerun", is_flag=True, help="Redo runs already finished in --out.")
@click.option("--jobs", type=click.IntRange(min=1), default=os.cpu_count() or 1, show_default="CPU count",
              help="Runs in parallel processes.")
@click.option("--series-every", type=click.IntRange(min=1), default=10, show_default=True,
              help="Store every N-th tick of the time series.")
@click.option("--floor/--no-floor", "with_floor", default=True, show_default=True,
              help="Say whether each unsafe run is the controller's fault or the plant's "
                   "(kinematic and stiff counterfactual runs, docs/harness.md 'Plant floors').")
@click.option("--floor-stiffness", type=click.FloatRange(min=0.0, min_open=True), default=STIFF_KP,
              show_default=True,
              help="Joint stiffness (Nm/rad, every joint) of the stiff plant of the floors.")
@click.option("--floor-closed-loop", is_flag=True,
              help="Also run each unsafe run's controller in closed loop on the stiff plant.")
@scheduler_option
def stress_suite(solvers: str, scenarios: str, formulations: str, plant: str,
                 duration: float | None, preset: str, assignments: tuple[str, ...], out: Path,
                 rerun: bool, jobs: int, series_every: int, with_floor: bool,
                 floor_stiffness: float, floor_closed_loop: bool, scheduler: str | None) -> None:
    """Compare backends on every stress scenario in every formulation; write stress.md and figures into --out."""
    floor_settings = None
    if with_floor:
        floor_settings = FloorSettings(floor_stiffness, closed_loop=floor_closed_loop)
    _stress(solvers, scenarios, formulations, plant, duration, preset, assignments, out, rerun,
            jobs, series_every, floor_settings, scheduler)


@user_errors
def _stress(solvers: str, scenarios: str, formulations: str, plant: str, duration: float | None,
            preset: str, assignments: tuple[str, ...], out: Path, rerun: bool, jobs: int,
            series_every: int, floor_settings: FloorSettings | None = None,
            scheduler: str | None = None) -> None:
    names = _names(scenarios, "--scenarios")
    forms = _names(formulations, "--formulations")
    for formulation in forms:
        check_formulation(formulation)
    for name in names:
        qpbench.load_problem(name)  # every scenario is checked before any work
    for name in names:
        for formulation in forms:
            console.print(f"[bold]{name} ({formulation})[/bold]")
            _compare(name, solvers, plant, formulation, duration, 0, stress.folder(out, name, formulation), rerun,
                     False, jobs, series_every, preset, assignments, scheduler)
    if floor_settings is not None:
        _floors(out, names, forms, floor_settings, jobs)
        for name in names:
            for formulation in forms:
                html_report.write_report(stress.folder(out, name, formulation))  # with the floors
    paths = write_stress_report(out, names, forms)
    console.print(f"stress suite in {out}/: {', '.join(p.name for p in paths)}")


def _floors(out: Path, names: list[str], forms: list[str], settings: FloorSettings,
            jobs: int) -> None:
    """The floors of the suite's unsafe runs, a line each; an interrupt keeps what is recorded."""
    def report(label: str, done: int, total: int, record: dict[str, Any]) -> None:
        kin = record.get("kinematic") or {}
        rcm = kin.get("rcm_max_mm", float("nan"))
        what = record.get("error") or (f"kinematic RCM max {rcm:.3g} mm, "
                                       f"{'safe' if kin.get('safe') else 'unsafe'}")
        console.print(f"floor {done}/{total} {label}: {what}")

    try:
        with interrupts_as_keyboard_interrupt():
            stress.compute_floors(out, names, forms, settings, jobs, report)
    except KeyboardInterrupt:
        console.print(f"qpbench: interrupted; the floors recorded so far are kept in {out}/: "
                      "the same command resumes")
        sys.exit(INTERRUPTED)


def _names(spec: str, option: str) -> list[str]:
    """The comma-separated names of ``option``, each once; an error for none."""
    names = list(dict.fromkeys(s.strip() for s in spec.split(",") if s.strip()))
    if not names:
        raise ValueError(f"{option} is empty")
    return names


def stop(bar: Progress) -> None:
    """Stop ``bar`` if it was started (stopping one that never started prints an empty line)."""
    if bar.live.is_started:
        bar.stop()


def _comparison_progress(bar: Progress, parallel: bool) -> Callable[[str, float, int, int], None]:
    """A :data:`qpbench.experiments.compare.ProgressCallback` drawing on ``bar``: a row per run, or one row for a pool."""
    rows: dict[str, TaskID] = {}

    def update(label: str, fraction: float, done: int, total: int) -> None:
        bar.start()
        if parallel:
            if "pool" not in rows:
                rows["pool"] = bar.add_task(f"{total} runs in parallel", total=total)
            bar.update(rows["pool"], completed=done, description=f"{label} done")
            return
        if label not in rows:
            rows[label] = bar.add_task(label, total=1.0)
        bar.update(rows[label], completed=fraction)

    return update


def show_folder(out: Path, summaries: list[dict[str, Any]], title: str, left_out: list[str]) -> None:
    """Print the table of a rendered result folder, its warnings, and what was left out."""
    out_console.print(comparison_table(summaries, title))
    print_warnings(summaries)
    if left_out:
        console.print(f"[yellow]left out of the summary, recorded with another configuration than {out}/config.json: "
                      f"{', '.join(left_out)} (redo them, or choose another --out)[/yellow]")
    console.print(f"results in {out}/ (full table: {out / 'summary.md'}, report: {out / 'report.html'})")


def comparison_table(summaries: list[dict[str, Any]], title: str) -> Table:
    """The terminal's comparison table (:data:`qpbench.report.tables.TERMINAL_COLUMNS`), readable at 80 columns."""
    notes = "\n".join(tables.terminal_notes(summaries)) or None
    table = Table(title=title, caption=notes, box=None, pad_edge=False, header_style="bold")  # 2 spaces apart
    for index, (header, _) in enumerate(tables.TERMINAL_COLUMNS):
        table.add_column(Text(header), justify="left" if index == 0 else "right", no_wrap=True)  # Text: "[mm]" is no markup
    for row, summary in zip(tables.terminal_rows(summaries), summaries):
        bad = summary.get("error") or summary.get("failures") or summary.get("safe") is False
        table.add_row(*map(Text, row), style="red" if bad else None)
    return table


def print_warnings(summaries: list[dict[str, Any]]) -> None:
    """One line per run that crashed, and per breach (:func:`qpbench.sim.safety.warnings_of`): a red
    ``warning: BACKEND UNSAFE: ...`` where it makes the run unsafe, a yellow
    ``warning: BACKEND: ...`` where it does not."""
    for summary in summaries:
        if summary.get("error"):
            console.print(f"[red]{summary['backend']}: run crashed: {summary['error']}[/red]")
        for notice in warnings_of(summary):
            label = warning_label(summary["backend"], notice)
            console.print(Text(f"warning: {label}: {notice.text}",
                               style="red" if notice.unsafe else "yellow"))


@cli.command()
@click.argument("directory", type=click.Path(path_type=Path))
def report(directory: Path) -> None:
    """Re-render the tables, plots and report.html of a compare or bench folder without re-running."""
    _report(directory)


@user_errors
def _report(directory: Path) -> None:
    if (directory / "aggregate.json").exists():
        render_bench(files.writable_folder(directory))
        return
    rendered = render_folder(directory)
    show_folder(directory, rendered.summaries, rendered.title, rendered.left_out)


@cli.command()
@click.argument("problem")
@click.option("--solver", default=None, help="Backend name (one panel).")
@click.option("--solvers", default=None, help="Comma-separated backends, side by side (with --solver: after it).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="An .mp4 or .gif file (default: out/PROBLEM-BACKENDS.mp4).")
@duration_option
@plant_option
@formulation_option
@click.option("--fps", type=click.IntRange(min=1, max=120), default=30, show_default=True, help="Frames per second.")
@click.option("--size", default="640x480", show_default=True, help="Panel size WIDTHxHEIGHT in pixels (even).")
def video(problem: str, solver: str | None, solvers: str | None, out: Path | None, duration: float | None, plant: str,
          formulation: str | None, fps: int, size: str) -> None:
    """Render closed-loop runs of PROBLEM with MuJoCo (one panel per backend) into a video."""
    _video(problem, solver, solvers, out, duration, plant, formulation, fps, size)


@user_errors
def _video(problem_name: str, solver: str | None, solvers: str | None, out: Path | None, duration: float | None,
           plant: str, formulation: str | None, fps: int, size: str) -> None:
    from qpbench.report.video import RenderingUnavailable, make_video, parse_size

    if not (solver or solvers):
        raise ValueError("give --solver NAME or --solvers A,B")
    names = list(dict.fromkeys(parse_solvers(",".join(s for s in (solver, solvers) if s))))
    panel = parse_size(size)
    problem = qpbench.load_problem(problem_name, formulation=formulation)
    run_ticks(problem, duration)
    out = files.writable_file(out or Path("out") / f"{problem.name}-{'-'.join(map(files.file_stem, names))}.mp4")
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


@cli.command()
@click.argument("problem")
@click.option("--instances", "n_instances", type=click.IntRange(min=3), default=200, show_default=True,
              help="States collected (each becomes one instance per formulation).")
@click.option("--solvers", default="all", show_default=True, help="Comma-separated QP backends, or all.")
@click.option("--settings", "presets", default="default,low,mid,high", show_default=True,
              help="Accuracy presets, comma-separated.")
@click.option("--repeats", type=click.IntRange(min=1), default=3, show_default=True, help="Solves per timing (median).")
@seed_option
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Result folder (default: out/bench-PROBLEM).")
def bench(problem: str, n_instances: int, solvers: str, presets: str, repeats: int, seed: int, out: Path | None) -> None:
    """Solve a test set of (22) instances with every QP backend, cold and warm."""
    _bench(problem, n_instances, solvers, presets, repeats, seed, out)


@user_errors
def _bench(problem_name: str, n_instances: int, solvers: str, presets: str, repeats: int, seed: int,
           out: Path | None) -> None:
    from qpbench.experiments import bench as instance_bench

    available = instance_bench.qp_backends()
    names = list(available) if solvers == "all" else parse_solvers(solvers)
    not_qp = [n for n in names if n not in available]
    if not_qp:
        raise ValueError(f"not QP backends (the instance benchmark needs one): {', '.join(not_qp)}")
    chosen = [p.strip() for p in presets.split(",") if p.strip()]
    unknown = [p for p in chosen if p not in instance_bench.SETTINGS]
    if unknown or not chosen:
        raise ValueError(f"unknown settings {unknown}; choose from {', '.join(instance_bench.SETTINGS)}")
    problem = qpbench.load_problem(problem_name, seed=seed)
    run_ticks(problem)
    out = files.writable_folder(out or Path("out") / f"bench-{problem.name}")
    console.print(f"collecting {n_instances} states along a closed-loop run of {problem.name} ...")
    states = instance_bench.collect_states(problem, n_instances, seed)
    test_set = instance_bench.build_test_set(problem, states, FORMULATIONS_OF_22)
    with progress_bar() as bar:
        task = bar.add_task("solving", total=len(names) * len(chosen) * len(instance_bench.MODES))
        rows = instance_bench.run_benchmark(
            test_set, {n: available[n] for n in names}, chosen, repeats,
            progress=lambda label: bar.update(task, advance=1, description=label),
        )
    meta = {"problem": problem.name, "seed": seed, "repeats": repeats, "settings": chosen, "backends": names}
    instance_bench.write_outputs(out, rows, test_set, meta)
    record_environment(out)
    out_console.print((out / "report.md").read_text())
    render_bench(out)


def render_bench(out: Path) -> None:
    """The Pareto figure and report.html of an instance-benchmark folder."""
    from qpbench.report.figures import write_bench_figures

    write_bench_figures(out)
    console.print(f"results in {out}/, report: {html_report.write_report(out)}")


@cli.command()
@click.argument("problem")
@click.option("--solvers", default="all", show_default=True, help="Comma-separated backends, or all.")
@click.option("--ticks", type=click.IntRange(min=10), default=2000, show_default=True, help="Control ticks timed per backend.")
@formulation_option
@backend_options
def perf(problem: str, solvers: str, ticks: int, formulation: str | None, preset: str, assignments: tuple[str, ...]) -> None:
    """Per-tick time breakdown (model, solve, step, plant) against the naive qpsolvers path."""
    _perf(problem, solvers, ticks, formulation, preset, assignments)


@user_errors
def _perf(problem_name: str, solvers: str, ticks: int, formulation: str | None, preset: str = "default",
          assignments: tuple[str, ...] = ()) -> None:
    from qpbench.experiments.perf import PIECES, fused_summary, run_perf

    settings = parse_settings(assignments)
    names = resolve_backends(parse_solvers(solvers), preset, settings)
    problem = qpbench.load_problem(problem_name, formulation=formulation)
    if problem.formulation == "condensed":
        raise ValueError("perf compares against the naive path of (22) with psi, which formulation 'condensed' "
                         "eliminates: use --formulation paper or projected")
    run_ticks(problem, ticks * problem.dt)
    with progress_bar() as bar:
        task = bar.add_task("timing", total=len(names) + 4)
        rows, plant = run_perf(problem, names, ticks, progress=lambda label: bar.update(task, advance=1, description=label),
                               preset=preset, settings=settings)
    rows = sorted(rows, key=lambda r: r["tick_median_us"])
    for stat, label in (("median", "medians"), ("p99", "99th percentiles")):
        title = f"{problem.name} ({problem.formulation}), {ticks} ticks: microseconds per control tick, {label}"
        table = Table(title=title)
        extra = ["x naive", "failed %"] if stat == "median" else []
        for header in ["backend", *PIECES, *extra]:
            table.add_column(header, justify="right")
        for row in rows:
            cells = ["-" if math.isnan(row[f"{k}_{stat}_us"]) else f"{row[f'{k}_{stat}_us']:.1f}" for k in PIECES]
            if extra:
                cells += [f"{row['naive_ratio']:.2f}", f"{row['failed_pct']:.0f}"]
            table.add_row(row["backend"], *cells, style="red" if row["failed_pct"] else None)
        out_console.print(table)
    out_console.print(
        f"harness (MuJoCo step + bookkeeping, dynamic plant): median {plant['plant_median_us']:.1f} us, "
        f"p99 {plant['plant_p99_us']:.1f} us; 'x naive' = tick median / fastest naive tick median"
    )
    for line in fused_summary(rows):
        out_console.print(line)


@cli.command("export-controller")
@click.argument("problem")
@click.option("--solver", default="daqp", show_default=True,
              help="daqp: the QP of the formulation; daqp-hqp: the strict hierarchy (formulation hierarchy).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Folder to write.")
@formulation_option
def export_controller(problem: str, solver: str, out: Path, formulation: str | None) -> None:
    """Standalone C controller of PROBLEM (sources, header, driver, Makefile) for a loop without Python."""
    _export_controller(problem, solver, out, formulation)


@user_errors
def _export_controller(problem_name: str, solver: str, out: Path, formulation: str | None) -> None:
    from qpbench.backends import export

    problem = qpbench.load_problem(problem_name, formulation=formulation)
    written = export.export_controller(problem, files.writable_folder(out), solver)
    make = (out / "Makefile").read_text()
    form = "hierarchy" if solver == "daqp-hqp" else problem.formulation
    out_console.print(f"{problem.name} ({form}): {', '.join(p.name for p in written)} in {out}/")
    for key in ("DAQP_INCLUDE", "DAQP_LIB"):
        out_console.print(next(line for line in make.splitlines() if line.startswith(f"{key} ?=")).replace(" ?= ", "="))
    out_console.print(f"build: make -C {out}   (docs/deploy.md)")


@cli.command()
@click.argument("problem")
@click.option("--seeds", type=int, required=True, help="Number of seeded starts (seeds 0 .. N-1).")
@click.option("--solvers", required=True, help="Comma-separated backend names, or all.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Sweep folder (default: out/sweep-PROBLEM); a folder of the same sweep is resumed.")
@click.option("--workers", type=int, default=None, help="Local worker processes, one thread each [default: CPU count].")
@click.option("--scheduler", default=None, help="Address of a running Dask scheduler (tcp://host:8786) instead.")
@duration_option
@formulation_option
@plant_option
@backend_options
def sweep(problem: str, seeds: int, solvers: str, out: Path | None, workers: int | None, scheduler: str | None,
          duration: float | None, formulation: str | None, plant: str, preset: str, assignments: tuple[str, ...]) -> None:
    """Run every backend from N seeded starts of PROBLEM on a Dask cluster; write sweep.csv and a report."""
    _sweep(problem, seeds, solvers, out or Path("out") / f"sweep-{Path(problem).stem}", workers, scheduler,
           duration, formulation, plant, preset, assignments)


@user_errors
def _sweep(problem: str, seeds: int, solvers: str, out: Path, workers: int | None, scheduler: str | None,
           duration: float | None, formulation: str | None, plant: str, preset: str = "default",
           assignments: tuple[str, ...] = ()) -> None:
    from qpbench.experiments.executors import ClusterError
    from qpbench.report.sweep_report import STAT_COLUMNS, backend_stats

    counts, bar, rows = {"crashed": 0, "failed": 0}, progress_bar(), []

    def advance(result: dict[str, Any] | None, done: int, total: int) -> None:
        if not rows:  # the first call, once the tasks are submitted: bad input has been reported before
            bar.start()
            rows.append(bar.add_task("", total=total))
        if result is not None:
            counts["crashed"] += bool(result.get("error"))
            counts["failed"] += (result.get("failures") or 0) > 0
        bar.update(rows[0], completed=done,
                   description=f"{done}/{total} runs, {counts['crashed']} crashed, {counts['failed']} w/ failed ticks")

    try:
        outcome = qpbench.sweep(problem, parse_solvers(solvers), seeds, out, workers=workers, scheduler=scheduler,
                                duration=duration, formulation=formulation, plant=plant, preset=preset,
                                settings=parse_settings(assignments), progress=advance)
    except ClusterError as exc:
        stop(bar)
        click.echo(f"qpbench: error: {exc}; finished runs are kept in {out}/", err=True)
        raise SystemExit(1) from None
    except KeyboardInterrupt:
        stop(bar)
        console.print(f"interrupted: finished runs are kept in {out}/; run the same command to continue", soft_wrap=True)
        raise SystemExit(130) from None
    stop(bar)
    if outcome.kept:
        console.print(f"{outcome.kept} runs finished earlier, kept", soft_wrap=True)
    table = Table(title=f"sweep of {problem}: {len(outcome.rows)} runs")
    for _, header, _ in STAT_COLUMNS[:10]:
        table.add_column(Text(header), justify="right")  # Text: "[s]" is no markup
    for line in backend_stats(outcome.rows):
        table.add_row(*(tables.format_cell(line.get(k), f) for k, _, f in STAT_COLUMNS[:10]))
    out_console.print(table)
    console.print(f"results in {out}/ (sweep.csv, report.md, report.html)", soft_wrap=True)


def main() -> None:
    """Entry point of the ``qpbench`` console script."""
    cli(prog_name="qpbench")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
