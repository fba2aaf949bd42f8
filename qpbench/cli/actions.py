"""What each command does, once its options are parsed.

The library call, then what the terminal shows.

Each function here is a command's body (``qpbench/cli/__init__.py`` parses
the options): every input error it raises is turned into one line and exit
status 2 (:func:`qpbench.cli.options.user_errors`).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import click
from rich.progress import TaskID
from rich.table import Table
from rich.text import Text

import qpbench
from qpbench import api
from qpbench.backends.base import KINDS, parse_settings
from qpbench.cli.options import INTERRUPTED, names_of, parse_solvers, user_errors
from qpbench.common import files
from qpbench.experiments import stress
from qpbench.experiments.compare import interrupts_as_keyboard_interrupt, resolve_backends
from qpbench.experiments.environment import record_environment
from qpbench.experiments.floor import FloorSettings
from qpbench.experiments.runner import check_budget
from qpbench.model.problem import check_formulation
from qpbench.model.scenario import FORMULATIONS, FORMULATIONS_OF_22, ScenarioError
from qpbench.report import bench_report
from qpbench.report import html as html_report
from qpbench.report import tables
from qpbench.report.folder import render as render_folder
from qpbench.report.stress_report import write_stress_report
from qpbench.report.terminal import (
    comparison_progress,
    console,
    out_console,
    print_warnings,
    progress_bar,
    show_diff,
    show_folder,
    stop,
)
from qpbench.sim.harness import run_ticks


def list_problems_and_backends() -> None:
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
            table.add_row(
                KINDS.get(kind, kind) if i == 0 else "",
                name,
                ", ".join(aliases.get(name, [])),
                end_section=i == len(names) - 1,
            )
    out_console.print(table)
    if registry.unavailable:
        table = Table(title="backends unavailable here")
        for column in ("name", "reason"):
            table.add_column(column)
        for name, reason in registry.unavailable.items():
            table.add_row(name, f"[red]{reason}[/red]")
        out_console.print(table)


@user_errors
def show(problem_name: str, formulation: str | None) -> None:
    formulations = [formulation] if formulation else list(FORMULATIONS)
    table = Table(title=f"{problem_name}: problem (22) at q0, t = 0")
    for column in (
        "formulation",
        "x",
        "rows A",
        "rank A",
        "consistent",
        "LS residual",
        "min eig P",
        "cond W",
        "mu",
        "|E_rcm| [mm]",
    ):
        table.add_column(Text(column), justify="right")  # Text: "[mm]" is no markup
    for f in formulations:
        problem = qpbench.load_problem(problem_name, formulation=f)
        inst = problem.instance(problem.q0, 0.0)
        d = inst.diagnostics()
        table.add_row(
            f,
            str(inst.n),
            str(d["rows_A"]),
            str(d["rank_A"]),
            str(d["consistent"]),
            f"{d['eq_residual']:.1e}",
            f"{d['min_eig_P']:.3g}",
            f"{d['cond_W']:.2e}",
            f"{d['mu']:.4f}",
            f"{d['rcm_error_mm']:.2e}",
        )
    out_console.print(table)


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
    if json_file:
        files.writable_file(json_file)
    backend = qpbench.backend(name, preset=preset, **settings)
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
    if json_file:
        files.write_json(json_file, summary)
    out_console.print_json(json.dumps(summary))
    print_warnings([summary])


@user_errors
def compare(
    problem_name: str,
    solvers: str,
    plant: str,
    formulation: str | None,
    duration: float | None,
    seed: int,
    out: Path | None,
    rerun: bool,
    mu_gain: bool,
    jobs: int = 1,
    series_every: int = 1,
    preset: str = "default",
    assignments: tuple[str, ...] = (),
    scheduler: str | None = None,
    budget_us: float | None = None,
) -> None:
    settings = parse_settings(assignments)
    names = parse_solvers(solvers)
    problem = qpbench.load_problem(problem_name, formulation=formulation, seed=seed)
    target = out or Path("out") / f"{problem.name}-{problem.formulation}"
    bar = (
        progress_bar()
    )  # started by the first progress report: an input error prints only its line
    try:
        with interrupts_as_keyboard_interrupt():
            outcome = api.compare(
                problem,
                names,
                target,
                plant=plant,
                duration=duration,
                seed=seed,
                mu_gain=mu_gain,
                jobs=jobs,
                scheduler=scheduler,
                series_every=series_every,
                rerun=rerun,
                preset=preset,
                settings=settings,
                budget_us=budget_us,
                progress=comparison_progress(bar, parallel=jobs > 1 or scheduler is not None),
            )
    except KeyboardInterrupt:
        stop(bar)
        kept = len(list(target.glob("runs/*/*.json")))
        console.print(
            f"qpbench: interrupted; {kept} finished runs are kept in {target}/: the same command "
            "resumes"
        )
        sys.exit(INTERRUPTED)
    finally:
        stop(bar)
    for name in outcome.kept:
        console.print(f"{name}: finished earlier, kept (use --rerun to redo)")
    show_folder(outcome.out, outcome.summaries, outcome.title, outcome.left_out)


@user_errors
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
    floor_settings: FloorSettings | None = None,
    scheduler: str | None = None,
) -> None:
    names = names_of(scenarios, "--scenarios")
    forms = names_of(formulations, "--formulations")
    for formulation in forms:
        check_formulation(formulation)
    for name in names:
        qpbench.load_problem(name)  # every scenario is checked before any work
    for name in names:
        for formulation in forms:
            taken = stress.takers(parse_solvers(solvers), formulation)
            console.print(f"[bold]{name} ({formulation})[/bold]")
            if not taken:  # every backend named refuses it (Backend.refusal)
                console.print(f"no backend of --solvers solves formulation {formulation}")
                continue
            compare(
                name,
                ",".join(taken),
                plant,
                formulation,
                duration,
                0,
                stress.folder(out, name, formulation),
                rerun,
                False,
                jobs,
                series_every,
                preset,
                assignments,
                scheduler,
            )
    if floor_settings is not None:
        floors(out, names, forms, floor_settings, jobs)
        for name in names:
            for formulation in forms:
                html_report.write_report(stress.folder(out, name, formulation))  # with the floors
    paths = write_stress_report(out, names, forms)
    console.print(f"stress suite in {out}/: {', '.join(p.name for p in paths)}")


def floors(
    out: Path, names: list[str], forms: list[str], settings: FloorSettings, jobs: int
) -> None:
    """The floors of the suite's unsafe runs, a line each; an interrupt keeps what is recorded."""

    def report(label: str, done: int, total: int, record: dict[str, Any]) -> None:
        kin = record.get("kinematic") or {}
        rcm = kin.get("rcm_max_mm", float("nan"))
        what = record.get("error") or (
            f"kinematic RCM max {rcm:.3g} mm, {'safe' if kin.get('safe') else 'unsafe'}"
        )
        console.print(f"floor {done}/{total} {label}: {what}")

    try:
        with interrupts_as_keyboard_interrupt():
            stress.compute_floors(out, names, forms, settings, jobs, report)
    except KeyboardInterrupt:
        console.print(
            f"qpbench: interrupted; the floors recorded so far are kept in {out}/: "
            "the same command resumes"
        )
        sys.exit(INTERRUPTED)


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
def bench(
    problem_name: str,
    n_instances: int,
    solvers: str,
    presets: str,
    repeats: int,
    seed: int,
    out: Path | None,
) -> None:
    from qpbench.experiments import bench as instance_bench
    from qpbench.experiments import test_set as test_set_

    available = instance_bench.qp_backends()
    names = list(available) if solvers == "all" else parse_solvers(solvers)
    not_qp = [n for n in names if n not in available]
    if not_qp:
        raise ValueError(f"not QP backends (the instance benchmark needs one): {', '.join(not_qp)}")
    chosen = [p.strip() for p in presets.split(",") if p.strip()]
    unknown = [p for p in chosen if p not in instance_bench.PRESETS]
    if unknown or not chosen:
        raise ValueError(
            f"--presets: unknown {unknown}; choose from {', '.join(instance_bench.PRESETS)}"
        )
    problem = qpbench.load_problem(problem_name, seed=seed)
    run_ticks(problem)
    out = files.writable_folder(out or Path("out") / f"bench-{problem.name}")
    record_environment(out)  # the machine at the start (its load before the benchmark's)
    console.print(f"collecting {n_instances} states along a closed-loop run of {problem.name} ...")
    states = test_set_.collect_states(problem, n_instances, seed)
    test_set = test_set_.build_test_set(problem, states, FORMULATIONS_OF_22)
    with progress_bar() as bar:
        task = bar.add_task("solving", total=len(names) * len(chosen) * len(instance_bench.MODES))
        rows = instance_bench.run_benchmark(
            test_set,
            {n: available[n] for n in names},
            chosen,
            repeats,
            progress=lambda label: bar.update(task, advance=1, description=label),
        )
    meta = {
        "problem": problem.name,
        "seed": seed,
        "repeats": repeats,
        "presets": chosen,
        "backends": names,
    }
    settings = {
        f"{name} ({preset})": available[name](preset=preset).effective_settings()
        for name in names
        for preset in chosen
    }
    bench_report.write_outputs(out, rows, test_set, meta, settings)
    out_console.print((out / "report.md").read_text())
    render_bench(out)


def render_bench(out: Path) -> None:
    """The Pareto figure and report.html of an instance-benchmark folder."""
    from qpbench.report.bench_report import write_bench_figures

    write_bench_figures(out)
    console.print(f"results in {out}/, report: {html_report.write_report(out)}")


@user_errors
def perf(
    problem_name: str,
    solvers: str,
    ticks: int,
    formulation: str | None,
    preset: str = "default",
    assignments: tuple[str, ...] = (),
    budget_us: float | None = None,
) -> None:
    from qpbench.experiments.perf import PIECES, deadline, fused_summary, run_perf

    settings = parse_settings(assignments)
    check_budget(budget_us)
    names = resolve_backends(parse_solvers(solvers), preset, settings)
    problem = qpbench.load_problem(problem_name, formulation=formulation)
    if problem.formulation == "condensed":
        raise ValueError(
            "perf compares against the naive path of (22) with psi, which formulation 'condensed' "
            "eliminates: use --formulation paper or projected"
        )
    run_ticks(problem, ticks * problem.dt)
    with progress_bar() as bar:
        task = bar.add_task("timing", total=len(names) + 4)
        rows, plant = run_perf(
            problem,
            names,
            ticks,
            progress=lambda label: bar.update(task, advance=1, description=label),
            preset=preset,
            settings=settings,
            budget_us=budget_us,
        )
    rows = sorted(rows, key=lambda r: r["tick_median_us"])
    for stat, label in (("median", "medians"), ("p99", "99th percentiles")):
        title = (
            f"{problem.name} ({problem.formulation}), {ticks} ticks: microseconds per control "
            f"tick, {label}"
        )
        table = Table(title=title)
        extra = ["x naive", "failed %", "miss %"] if stat == "median" else []
        for header in ["backend", *PIECES, *extra]:
            table.add_column(header, justify="right")
        for row in rows:
            cells = [
                "-" if math.isnan(row[f"{k}_{stat}_us"]) else f"{row[f'{k}_{stat}_us']:.1f}"
                for k in PIECES
            ]
            if extra:
                cells += [
                    f"{row['naive_ratio']:.2f}",
                    f"{row['failed_pct']:.0f}",
                    f"{row['deadline_miss_pct']:.1f}",
                ]
            table.add_row(row["backend"], *cells, style="red" if row["failed_pct"] else None)
        out_console.print(table)
    out_console.print(
        "harness (MuJoCo step + bookkeeping, dynamic plant): median "
        f"{plant['plant_median_us']:.1f} us, p99 {plant['plant_p99_us']:.1f} us; 'x naive' = tick "
        "median / fastest naive tick median; 'miss %' = ticks over "
        f"{deadline(problem, budget_us):g} us"
    )
    for line in fused_summary(rows):
        out_console.print(line)


@user_errors
def export_controller(problem_name: str, solver: str, out: Path, formulation: str | None) -> None:
    from qpbench.backends import export

    problem = qpbench.load_problem(problem_name, formulation=formulation)
    written = export.export_controller(problem, files.writable_folder(out), solver)
    make = (out / "Makefile").read_text()
    form = "hierarchy" if solver == "daqp-hqp" else problem.formulation
    out_console.print(f"{problem.name} ({form}): {', '.join(p.name for p in written)} in {out}/")
    for key in ("DAQP_INCLUDE", "DAQP_LIB"):
        out_console.print(
            next(line for line in make.splitlines() if line.startswith(f"{key} ?=")).replace(
                " ?= ", "="
            )
        )
    out_console.print(f"build: make -C {out}   (docs/deploy.md)")


@user_errors
def sweep(
    problem: str,
    seeds: int,
    solvers: str,
    out: Path,
    workers: int | None,
    scheduler: str | None,
    duration: float | None,
    formulation: str | None,
    plant: str,
    preset: str = "default",
    assignments: tuple[str, ...] = (),
) -> None:
    from qpbench.experiments.executors import ClusterError
    from qpbench.report.sweep_report import STAT_COLUMNS, backend_stats

    counts, bar = {"crashed": 0, "failed": 0}, progress_bar()
    rows: list[TaskID] = []

    def advance(result: dict[str, Any] | None, done: int, total: int) -> None:
        if (
            not rows
        ):  # the first call, once the tasks are submitted: bad input has been reported before
            bar.start()
            rows.append(bar.add_task("", total=total))
        if result is not None:
            counts["crashed"] += bool(result.get("error"))
            counts["failed"] += (result.get("failures") or 0) > 0
        bar.update(
            rows[0],
            completed=done,
            description=(
                f"{done}/{total} runs, {counts['crashed']} crashed, {counts['failed']} w/ failed "
                "ticks"
            ),
        )

    try:
        outcome = qpbench.sweep(
            problem,
            parse_solvers(solvers),
            seeds,
            out,
            workers=workers,
            scheduler=scheduler,
            duration=duration,
            formulation=formulation,
            plant=plant,
            preset=preset,
            settings=parse_settings(assignments),
            progress=advance,
        )
    except ClusterError as exc:
        stop(bar)
        click.echo(f"qpbench: error: {exc}; finished runs are kept in {out}/", err=True)
        raise SystemExit(1) from None
    except KeyboardInterrupt:
        stop(bar)
        console.print(
            f"interrupted: finished runs are kept in {out}/; run the same command to continue",
            soft_wrap=True,
        )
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
