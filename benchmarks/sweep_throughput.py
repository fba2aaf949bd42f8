"""Throughput of ``qpbench sweep``: runs per minute on 1 and 2 workers.

docs/performance.md, "Sweeps".

On the same (backend, seed) tasks, in one process and one sitting::

    python benchmarks/sweep_throughput.py --problem sinusoid_random --backend daqp-native --seeds 60
    --duration 5

1. a plain loop of ``qpbench.run(problem, backend, duration, seed)``, one
   process (the baseline: what a user would write without Dask; it loads
   the scenario for every run);
2. a loop of the sweep's own task function in this process
   (``qpbench.experiments.runner.execute``: the scenario loaded once, the seed applied per run, the
   start offsets; no Dask);
3. ``qpbench.sweep`` on a local cluster of 1 worker, then of 2 workers
   (the task phase is timed from the first to the last finished task, the
   cluster's start-up separately);

each ``--repeats`` times in rotating order (medians reported).  From them:
runs per minute, the scaling ratio (2-worker rate / 1-worker rate), the
cost of Dask per task ((1-worker task phase - task loop) / tasks: scheduling,
transfers, the client's task files; and, free of the runs' noise, the time
per task of 1000 no-op tasks through a 1-worker cluster), and the
projected wall time of ``--project-starts`` starts x ``--project-backends``
backends on ``--project-cores`` cores: the mean cost of one run of the
scenario's duration over every available backend (each timed once for
``--backend-duration`` s and scaled linearly in ticks), times the number of
runs, divided by the cores and by the per-core efficiency measured at 2
workers, plus the Dask cost per task.

Timings depend on the machine and its load (a shared machine gives noisy
figures: rerun on a quiet one).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import qpbench


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="sinusoid_random")
    parser.add_argument("--backend", default="daqp-native")
    parser.add_argument("--seeds", type=int, default=60, help="tasks per measurement")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds simulated per run")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument(
        "--backend-duration",
        type=float,
        default=2.0,
        help="seconds simulated when timing each backend for the projection",
    )
    parser.add_argument("--project-starts", type=int, default=10_000)
    parser.add_argument("--project-backends", type=int, default=12)
    parser.add_argument("--project-cores", type=int, default=100)
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    return parser.parse_args(argv)


def plain_loop(args: argparse.Namespace) -> float:
    """Seconds for the tasks as a plain loop of ``qpbench.run`` in this process."""
    start = time.perf_counter()
    for seed in range(args.seeds):
        qpbench.run(args.problem, args.backend, duration=args.duration, seed=seed)
    return time.perf_counter() - start


def task_loop(args: argparse.Namespace) -> float:
    """Seconds for the tasks as a loop of the sweep's task function in this process (no Dask)."""
    from qpbench.experiments import runner

    setup = runner.make_setup(args.problem, None, "dynamic", args.duration, 0)
    start = time.perf_counter()
    for seed in range(args.seeds):
        runner.execute(setup, runner.Task(args.backend, seed))
    return time.perf_counter() - start


def dask_sweep(args: argparse.Namespace, workers: int) -> tuple[float, float, float]:
    """(start-up s, task phase s, CPU share) of the tasks on ``workers`` local workers.

    The tasks run as ``qpbench.sweep`` runs them.

    The CPU share is the workers' CPU time in the tasks over ``workers`` x the
    task phase: what of their cores the workers actually got (1 on a quiet machine).
    """
    marks: dict[str, float] = {}

    def progress(row: dict[str, Any] | None, done: int, total: int) -> None:
        marks.setdefault("first", time.perf_counter())
        marks["last"] = time.perf_counter()

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        outcome = qpbench.sweep(
            args.problem,
            [args.backend],
            args.seeds,
            Path(out) / "sweep",
            workers=workers,
            duration=args.duration,
            progress=progress,
            report=False,
        )
    phase = marks["last"] - marks["first"]
    return (
        marks["first"] - start,
        phase,
        sum(row["cpu_s"] for row in outcome.rows) / (workers * phase),
    )


def round_trip_ms(count: int = 1000) -> float:
    """Milliseconds per task of ``count`` no-op tasks through a 1-worker local cluster.

    Dask's own cost.
    """
    from distributed import as_completed

    from qpbench.experiments.executors import DaskCluster

    with DaskCluster(1) as cluster:
        client = cluster.client
        client.submit(abs, -1, pure=False).result()  # the worker is up
        start = time.perf_counter()
        for _ in as_completed(client.map(abs, range(-count, 0), pure=False)):
            pass
        return 1e3 * (time.perf_counter() - start) / count


def backend_seconds(args: argparse.Namespace) -> dict[str, float]:
    """Wall seconds of one run of the scenario's duration per available backend.

    Scaled from a shorter run.
    """
    duration = qpbench.load_problem(args.problem).duration
    seconds = {}
    for name in qpbench.registry().names():
        start = time.perf_counter()
        qpbench.run(args.problem, name, duration=args.backend_duration, seed=0)
        seconds[name] = (time.perf_counter() - start) * duration / args.backend_duration
    return seconds


def measure(args: argparse.Namespace) -> dict[str, Any]:
    """Every figure of the module docstring, medians over ``args.repeats``."""
    keys = ("loop", "task_loop", "startup_1", "tasks_1", "cpu_1", "startup_2", "tasks_2", "cpu_2")
    times: dict[str, list[float]] = {key: [] for key in keys}
    load = [os.getloadavg()[0]]
    steps = [("loop", None), ("task_loop", None), ("1", 1), ("2", 2)]
    for repeat in range(args.repeats):
        for name, workers in steps[repeat % 4 :] + steps[: repeat % 4]:
            if workers is None:
                times[name].append(plain_loop(args) if name == "loop" else task_loop(args))
            else:
                startup, tasks, cpu = dask_sweep(args, workers)
                times[f"startup_{name}"].append(startup)
                times[f"tasks_{name}"].append(tasks)
                times[f"cpu_{name}"].append(cpu)
            load.append(os.getloadavg()[0])
    med = {key: statistics.median(values) for key, values in times.items()}
    n = args.seeds
    rate = {key: 60.0 * n / med[key] for key in ("loop", "task_loop", "tasks_1", "tasks_2")}
    scaling = rate["tasks_2"] / rate["tasks_1"]
    overhead_s = (med["tasks_1"] - med["task_loop"]) / n
    round_trip = round_trip_ms()
    per_backend = backend_seconds(args)
    mean_run_s = statistics.mean(per_backend.values())
    runs = args.project_starts * args.project_backends
    efficiency = scaling / 2.0
    projected_s = runs * (mean_run_s / efficiency + max(overhead_s, 0.0)) / args.project_cores
    return {
        "problem": args.problem,
        "backend": args.backend,
        "tasks": n,
        "duration_s": args.duration,
        "repeats": args.repeats,
        "seconds": med,
        "load_average_1min": load,
        "runs_per_minute": rate,
        "scaling_ratio": scaling,
        "dask_cost_per_task_ms": 1e3 * overhead_s,
        "noop_round_trip_ms": round_trip,
        "reload_per_task_ms": 1e3 * (med["loop"] - med["task_loop"]) / n,
        "backend_run_s": per_backend,
        "mean_run_s": mean_run_s,
        "projection": {
            "starts": args.project_starts,
            "backends": args.project_backends,
            "cores": args.project_cores,
            "per_core_efficiency": efficiency,
            "wall_h": projected_s / 3600.0,
        },
    }


def markdown(figures: dict[str, Any]) -> str:
    """The figures as the tables of docs/performance.md."""
    s, r, p = figures["seconds"], figures["runs_per_minute"], figures["projection"]
    lines = [
        f"{figures['tasks']} runs of {figures['problem']} / {figures['backend']}, "
        f"{figures['duration_s']:g} s each, median of {figures['repeats']}:",
        "",
        "| | wall [s] | runs per minute |",
        "|---|---|---|",
        f"| plain loop of qpbench.run (1 process) | {s['loop']:.1f} | {r['loop']:.1f} |",
        f"| loop of the sweep's task function (1 process, no Dask) | {s['task_loop']:.1f} | "
        f"{r['task_loop']:.1f} |",
        f"| sweep, 1 worker (task phase; start-up {s['startup_1']:.1f} s) | {s['tasks_1']:.1f} | "
        f"{r['tasks_1']:.1f} |",
        f"| sweep, 2 workers (task phase; start-up {s['startup_2']:.1f} s) | {s['tasks_2']:.1f} | "
        f"{r['tasks_2']:.1f} |",
        "",
        f"CPU share the workers got: {s['cpu_1']:.2f} (1 worker), {s['cpu_2']:.2f} (2 workers); "
        "1-minute load average along the measurement: "
        f"{', '.join(f'{x:.1f}' for x in figures['load_average_1min'])}",
        "",
        f"scaling ratio 2/1 workers: {figures['scaling_ratio']:.2f}; Dask cost per task (1 worker "
        f"- task loop): {figures['dask_cost_per_task_ms']:+.1f} ms; reloading the scenario per run "
        f"(loop - task loop): {figures['reload_per_task_ms']:+.1f} ms; a no-op task through the "
        f"cluster: {figures['noop_round_trip_ms']:.2f} ms",
        "",
        "| backend | s per run of the scenario's duration |",
        "|---|---|",
        *[
            f"| {name} | {sec:.2f} |"
            for name, sec in sorted(figures["backend_run_s"].items(), key=lambda kv: kv[1])
        ],
        "",
        f"projection: {p['starts']} starts x {p['backends']} backends on {p['cores']} cores, mean "
        f"run {figures['mean_run_s']:.2f} s, per-core efficiency {p['per_core_efficiency']:.2f}: "
        f"{p['wall_h']:.1f} h",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    figures = measure(args)
    print(markdown(figures))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
