"""What the experiment commands do (compare, stress, sweep, bench, perf), once parsed.

The library call, then what the terminal shows; :mod:`qpbench.cli.actions` holds
the other commands' bodies, under the same rule: every input error raised here
becomes one line and exit status 2 (:func:`qpbench.cli.options.user_errors`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click
from rich.progress import TaskID

import qpbench
from qpbench import api
from qpbench.backends.base import parse_settings
from qpbench.cli.actions import render_bench
from qpbench.cli.options import INTERRUPTED, names_of, parse_solvers, user_errors
from qpbench.common import files
from qpbench.experiments import stress
from qpbench.experiments.catalog import NAIVE_FORMULATIONS
from qpbench.experiments.compare import interrupts_as_keyboard_interrupt, resolve_backends
from qpbench.experiments.default_set import default_backends
from qpbench.experiments.environment import record_environment
from qpbench.experiments.floor import FloorSettings
from qpbench.experiments.runner import check_budget
from qpbench.model.problem import check_formulation
from qpbench.model.scenario import FORMULATIONS_OF_22
from qpbench.report import bench_report
from qpbench.report import html as html_report
from qpbench.report import grids
from qpbench.report.stress_report import write_stress_report
from qpbench.report.terminal import (
    comparison_progress,
    console,
    out_console,
    print_grid,
    progress_bar,
    show_folder,
    stop,
)
from qpbench.sim.series import run_ticks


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
    mu_gain: str,
    jobs: int = 1,
    series_every: int = 1,
    preset: str = "default",
    assignments: tuple[str, ...] = (),
    scheduler: str | None = None,
    budget_us: float | None = None,
) -> None:
    settings = parse_settings(assignments)
    names = [] if solvers == "default" else parse_solvers(solvers)
    problem = qpbench.load_problem(problem_name, formulation=formulation, seed=seed)
    names = names or default_set(problem.formulation)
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


def default_set(formulation: str) -> list[str]:
    """``compare --solvers default`` in ``formulation``, with a line for each backend left out."""
    names, left_out = default_backends(formulation)
    for name, why in left_out.items():
        console.print(f"default set: {name} left out: {why}", soft_wrap=True)
    return names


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
    resolve_backends(parse_solvers(solvers), preset, parse_settings(assignments))
    for name in names:  # every scenario, the duration and the backends checked before any work
        run_ticks(qpbench.load_problem(name), duration)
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
                "none",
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
        steps = len(names) * len(chosen) * len(instance_bench.MODES)
        task = bar.add_task("solving", total=steps, unit="backend-preset-modes")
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
    aggregate = json.loads((out / "aggregate.json").read_text())
    for formulation in sorted({a["formulation"] for a in aggregate}):
        title = f"{problem.name} ({formulation}): {n_instances} instances, cold and warm"
        print_grid(grids.bench_grid(aggregate, formulation), title)
    console.print(f"full tables and residuals: {out / 'report.md'}")
    render_bench(out)


@user_errors
def perf(
    problem_name: str,
    solvers: str,
    ticks: int,
    formulation: str | None,
    preset: str = "default",
    assignments: tuple[str, ...] = (),
    budget_us: float | None = None,
    json_file: Path | None = None,
) -> None:
    from qpbench.experiments.perf import PIECES, deadline, fused_summary, run_perf
    from qpbench.report import perf_json

    settings = parse_settings(assignments)
    check_budget(budget_us)
    names = resolve_backends(parse_solvers(solvers), preset, settings)
    problem = qpbench.load_problem(problem_name, formulation=formulation)
    run_ticks(problem, ticks * problem.dt)
    if json_file:
        files.writable_file(json_file)
    with progress_bar() as bar:
        task = bar.add_task("timing", total=len(names) + 4, unit="timings")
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
        print_grid(grids.perf_grid(rows, stat, PIECES), title)
    out_console.print(
        "harness (MuJoCo step + bookkeeping, dynamic plant): median "
        f"{plant['plant_median_us']:.1f} us, p99 {plant['plant_p99_us']:.1f} us; 'x naive' = tick "
        "median / fastest naive tick median; 'miss %' = ticks over "
        f"{deadline(problem, budget_us):g} us"
    )
    if problem.formulation not in NAIVE_FORMULATIONS:
        out_console.print(
            f"no naive path for {problem.formulation} (it is (22) with psi: paper or projected); "
            "compare the backends with each other"
        )
    for line in fused_summary(rows):
        out_console.print(line)
    if json_file:
        table = perf_json.perf_table(
            problem.name, problem.formulation, ticks, rows, plant, deadline(problem, budget_us)
        )
        perf_json.write_tables(json_file, [table])
        console.print(f"timings: {json_file}")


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
    from qpbench.report.sweep_stats import TERMINAL_COLUMNS, backend_stats

    counts, bar = {"crashed": 0, "failed": 0}, progress_bar()
    rows: list[TaskID] = []

    def advance(result: dict[str, Any] | None, done: int, total: int) -> None:
        if (
            not rows
        ):  # the first call, once the tasks are submitted: bad input has been reported before
            bar.start()
            rows.append(bar.add_task("", total=total, unit="runs"))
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
    title = f"sweep of {problem}: {len(outcome.rows)} runs"
    print_grid(grids.sweep_grid(backend_stats(outcome.rows), TERMINAL_COLUMNS), title)
    console.print(f"results in {out}/ (sweep.csv, report.md, report.html)", soft_wrap=True)
