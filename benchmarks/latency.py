"""Solve latency of every QP backend on the same run of instances, side by side.

The instances are consecutive control ticks of a kinematic run of the
scenario (q put back on the trocar each tick, :func:`trocar_rollout`),
so that the persistent backends are warm-started as in closed loop.  Each
backend is reset, then stepped through the whole run, ``--repeats`` times;
``solve_time_us`` of every step is kept (the backend's own work only, one
clock for all), and so is the wall time of the whole ``step`` call
(validation and residuals included).  The baseline ``naive <solver>`` rows
time a fresh ``qpsolvers.solve_qp`` call on the same matrices.

Usage::

    python benchmarks/latency.py --ticks 100 --repeats 10

prints a Markdown table: median, p95, p99 and max of the solve time (µs),
median of the whole step, mean iterations and the statuses.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import qpsolvers

import qpbench
from qpbench.common.timing import Timer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' state helpers
from states import trocar_rollout  # noqa: E402


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="sinusoid", help="scenario name or TOML path")
    parser.add_argument(
        "--formulation", default=None, help="paper, projected or condensed (scenario's default)"
    )
    parser.add_argument("--preset", default="default", help="accuracy preset of every backend")
    parser.add_argument(
        "--ticks", type=int, default=100, help="consecutive control ticks of the run"
    )
    parser.add_argument("--repeats", type=int, default=10, help="passes over the run per backend")
    parser.add_argument(
        "--backends", default="all", help="comma-separated backend names, or all (QP + nullspace)"
    )
    return parser.parse_args()


def percentiles(samples: list[float]) -> tuple[float, float, float, float]:
    """Median, p95, p99 and max of ``samples``."""
    a = np.asarray(samples)
    return (
        float(np.median(a)),
        float(np.percentile(a, 95)),
        float(np.percentile(a, 99)),
        float(a.max()),
    )


def time_backend(
    name: str, preset: str, problem: qpbench.Problem, instances: list, repeats: int
) -> dict:
    """Solve times (µs), whole-step times, iterations and statuses of ``name`` over the run."""
    backend = qpbench.backend(name, preset=preset)
    solve, step, iterations, statuses = [], [], [], Counter()
    for _ in range(repeats):
        backend.reset(problem, problem.q0)
        for inst in instances:
            start = time.perf_counter_ns()
            s = backend.step(inst, problem.dt)
            step.append((time.perf_counter_ns() - start) * 1e-3)
            solve.append(s.solve_time_us)
            iterations.append(s.iterations)
            statuses[s.status.value] += 1
    return {
        "solve": solve,
        "step": step,
        "iterations": float(np.mean(iterations)),
        "statuses": statuses,
    }


def time_naive(solver: str, instances: list, repeats: int) -> dict:
    """A fresh ``qpsolvers.solve_qp`` call per instance, timed around that call."""
    solve = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(repeats):
            for i in instances:
                with Timer() as timer:
                    qpsolvers.solve_qp(i.P, i.q, A=i.A, b=i.b, lb=i.lb, ub=i.ub, solver=solver)
                solve.append(timer.us)
    return {"solve": solve, "step": solve, "iterations": float("nan"), "statuses": Counter()}


def row(label: str, result: dict) -> str:
    """One Markdown table row."""
    med, p95, p99, worst = percentiles(result["solve"])
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(result["statuses"].items())) or "-"
    its = "-" if np.isnan(result["iterations"]) else f"{result['iterations']:.1f}"
    return (
        f"| {label} | {med:.1f} | {p95:.1f} | {p99:.1f} | {worst:.0f} | "
        f"{np.median(result['step']):.1f} | {its} | {statuses} |"
    )


def main() -> None:
    args = parse_args()
    problem = qpbench.load_problem(args.problem, formulation=args.formulation)
    states = trocar_rollout(problem, args.ticks, problem.dt)
    instances = [problem.instance(q, t) for q, t in states]
    registry = qpbench.registry()
    qp = [n for n, f in registry.available.items() if f.is_qp] + ["nullspace"]
    names = qp if args.backends == "all" else args.backends.split(",")
    print(
        f"problem {problem.name}, formulation {problem.formulation}, preset {args.preset}, "
        f"{args.ticks} consecutive ticks x {args.repeats} repeats; Python "
        f"{platform.python_version()}, {platform.machine()}, qpsolvers {qpsolvers.__version__}\n"
    )
    print(
        "| backend | median µs | p95 µs | p99 µs | max µs | step median µs | iterations "
        "| statuses |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name in sorted(names, key=lambda n: (n.replace("-native", ""), n)):
        print(
            row(name, time_backend(name, args.preset, problem, instances, args.repeats)), flush=True
        )
    for solver in sorted(qpsolvers.available_solvers):
        print(
            row(f"naive solve_qp({solver})", time_naive(solver, instances, args.repeats)),
            flush=True,
        )


if __name__ == "__main__":
    main()
