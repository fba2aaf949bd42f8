"""Per-tick time breakdown of every backend, against the naive path, in one run.

``qpbench perf PROBLEM`` (``docs/performance.md``).  For each backend a
closed loop of ``ticks`` control periods on the dynamic (MuJoCo) plant is
timed piece by piece, every piece as median and p99:

- ``model``: the kinematics alone (tip, J_T, J_rcm, J◇h, mu, ...) as their
  own compiled function, on the same state: the model-evaluation share;
- ``instance``: model evaluation and QP assembly, i.e. ``problem.instance``,
  one call of the compiled CasADi graph of (20)-(22) (the assembly is the
  difference to ``model``);
- ``solve``: the backend's own solve time (``StepResult.solve_time_us``);
- ``internal``: the solver's own timing of its update and solve, where it
  reports one (``StepResult.info["internal_us"]``: OSQP, ProxQP, DAQP's
  solve only); ``solve - internal`` is the cost of its Python interface;
- ``step``: all of ``backend.step`` (checks, solve, residuals, status);
- ``plant``: ``plant.apply``, the MuJoCo simulation of one period;
- ``tick``: ``instance + step``, what a 1 kHz controller must fit; for a
  fused backend (``Backend.fused``: ``daqp-compiled``, the whole tick in C)
  the one ``backend.tick`` call, with ``instance`` left empty, and the C
  clock of its generated QP function in ``c_model_median_us``;
- ``failed``: the share of failed ticks (a failed step is fast and worthless:
  compare only backends that do not fail);
- ``deadline_miss_pct``: the share of ticks whose ``tick`` exceeds the deadline
  (the control period, or ``budget_us``), as the harness's ``deadline_miss_pct``.

The naive path is measured in the same run on the same states: the CasADi
kinematics called from Python as an SX function (``model``), (21)-(22)
assembled in numpy (:func:`naive_qp`; ``instance`` covers both), and a fresh
``qpsolvers.solve_qp`` call (``solve``).  The harness's own overhead per tick
(:func:`measure_plant`) is reported once.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any, Callable, Mapping

import numpy as np
import qpsolvers

from qpbench.backends.registry import backend as make_backend
from qpbench.experiments.catalog import NAIVE_FORMULATIONS
from qpbench.model.codegen import FlatEvaluator, compile_function
from qpbench.sim.plants import make_plant
from qpbench.model.problem import Problem
from qpbench.model.qp import N_PSI, N_TASK
from qpbench.common.timing import percentiles

#: qpsolvers solvers timed on the naive path.
NAIVE_SOLVERS = ("daqp", "proxqp", "osqp", "clarabel")
#: The timed pieces, in table order.
PIECES = ("model", "instance", "internal", "solve", "step", "plant", "tick")


def naive_qp(
    problem: Problem, q: np.ndarray, t: float, kin: dict[str, np.ndarray] | None = None
) -> tuple[np.ndarray, ...]:
    """(20)-(22) built the straightforward way: SX kinematics call, numpy assembly.

    Returns ``P, q, A, b, lb, ub`` of the problem's formulation (``paper``
    or ``projected``; x = [qdot; psi]).  ``kin`` is ``problem.kinematics(q,
    problem.rcm)`` if already evaluated.  An independent implementation of
    :func:`qpbench.model.qp.build_qp_function`, tested against it.
    """
    w = problem.weights
    kin = problem.kinematics(q, problem.rcm) if kin is None else kin
    X_d, Xd_dot = problem.target(t)
    J, J_rcm, N, JdH = kin["J_T"], kin["J_rcm"], kin["N"], kin["JdH"]
    v_d = -w["k1"] * (kin["tip"] - X_d) + Xd_dot
    v_rcm = -w["k2"] * kin["E_rcm"]
    Jr, vr = (J_rcm, v_rcm) if problem.formulation == "paper" else (N.T @ J_rcm, N.T @ v_rcm)
    nq = problem.nq
    K = np.kron(np.eye(3), J @ J.T)
    vec_I = np.eye(3).ravel(order="F")
    P = np.block(
        [
            [w["h1"] * np.eye(nq) + w["h2"] * J.T @ J + w["h3"] * Jr.T @ Jr, -w["h0"] * JdH],
            [-w["h0"] * JdH.T, w["h4"] * K.T @ K],
        ]
    )
    lin = np.concatenate([-w["h2"] * J.T @ v_d - w["h3"] * Jr.T @ vr, -w["h4"] * K.T @ vec_I])
    A = np.block(
        [
            [J, np.zeros((N_TASK, N_PSI))],
            [Jr, np.zeros((Jr.shape[0], N_PSI))],
            [np.zeros((N_PSI, nq)), K],
        ]
    )
    b = np.concatenate([v_d, vr, vec_I])
    lo, hi = problem.box(q)
    inf = np.full(N_PSI, np.inf)
    return P, lin, A, b, np.concatenate([lo, -inf]), np.concatenate([hi, inf])


def model_evaluator(problem: Problem) -> FlatEvaluator:
    """The kinematics of ``problem`` alone, compiled like the QP (the ``model`` column)."""
    return compile_function(problem.kinematics.function)


def _median_p99(values: list[float] | np.ndarray) -> tuple[float, float]:
    """Median and 99th percentile of the finite ``values`` (NaN, NaN if none is)."""
    median, p99 = percentiles(values, (50, 99))
    return (math.nan, math.nan) if median is None or p99 is None else (median, p99)


def _row(
    name: str,
    failed_pct: float,
    pieces: Mapping[str, list[float] | np.ndarray],
    budget_us: float = math.inf,
) -> dict[str, Any]:
    """A table row: median and p99 of each timed piece, and the share of ticks beyond budget.

    NaN where a piece was not measured; the share of ticks beyond ``budget_us`` is
    ``deadline_miss_pct``.
    """
    row: dict[str, Any] = {"backend": name, "failed_pct": failed_pct}
    for key in PIECES:
        row[f"{key}_median_us"], row[f"{key}_p99_us"] = _median_p99(pieces.get(key, []))
    ticks = np.asarray(pieces.get("tick", []), dtype=float)
    row["deadline_miss_pct"] = 100.0 * float(np.mean(ticks > budget_us)) if ticks.size else math.nan
    return row


def measure_backend(
    problem: Problem,
    name: str,
    ticks: int,
    model: FlatEvaluator | None = None,
    preset: str = "default",
    settings: dict[str, Any] | None = None,
    budget_us: float | None = None,
) -> tuple[dict[str, Any], list[tuple[np.ndarray, float]]]:
    """Time ``ticks`` closed-loop ticks of backend ``name`` on the dynamic plant.

    With ``preset`` and ``settings``.

    Also returns the states.  A failed step holds the robot (qdot = 0), as in the harness.
    ``budget_us`` is the deadline of ``deadline_miss_pct`` (the control period by default).
    """
    model = model or model_evaluator(problem)
    backend, plant = (
        make_backend(name, preset=preset, **(settings or {})),
        make_plant("dynamic", problem),
    )
    plant.reset(problem.q0)
    backend.reset(problem, problem.q0.copy())
    clock, hold = time.perf_counter_ns, np.zeros(problem.q0.size)
    us: dict[str, list[float]] = {key: [] for key in PIECES}
    states, failed, c_model = [], 0, []
    for k in range(ticks):
        t, q = k * problem.dt, plant.q.copy()
        states.append((q, t))
        t0 = clock()
        model(q, problem.rcm)
        t1 = clock()
        if backend.fused:  # instance and step in one call: the tick is the step
            step, _ = backend.tick(problem, q, t, problem.dt)
            t2 = t1
        else:
            inst = problem.instance(q, t)
            t2 = clock()
            step = backend.step(inst, problem.dt)
        t3 = clock()
        plant.apply(step.qdot if step.ok else hold)
        t4 = clock()
        spans = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t3 - t1)
        for key, span in zip(("model", "instance", "step", "plant", "tick"), spans):
            us[key].append(span * 1e-3)
        if backend.fused:
            us["instance"][-1] = math.nan
        c_model.append(step.info.get("model_us", math.nan))
        us["solve"].append(step.solve_time_us)
        us["internal"].append(step.info.get("internal_us", math.nan))
        failed += not step.ok
    row = _row(name, 100.0 * failed / ticks, us, deadline(problem, budget_us))
    row["c_model_median_us"] = _median_p99(c_model)[
        0
    ]  # a compiled tick's own clock of its QP function
    return row, states


def deadline(problem: Problem, budget_us: float | None) -> float:
    """The deadline of a tick in µs: ``budget_us``, else the control period."""
    return problem.dt * 1e6 if budget_us is None else float(budget_us)


def measure_naive(
    problem: Problem,
    solver: str,
    states: list[tuple[np.ndarray, float]],
    budget_us: float | None = None,
) -> dict[str, Any]:
    """The naive path on ``states``: SX kinematics + numpy assembly + fresh ``solve_qp``."""
    us: dict[str, list[float]] = {key: [] for key in ("model", "instance", "solve", "tick")}
    clock = time.perf_counter_ns
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for q, t in states:
            t0 = clock()
            kin = problem.kinematics(q, problem.rcm)
            t1 = clock()
            P, lin, A, b, lb, ub = naive_qp(problem, q, t, kin)
            t2 = clock()
            qpsolvers.solve_qp(P, lin, A=A, b=b, lb=lb, ub=ub, solver=solver)
            t3 = clock()
            for key, span in zip(us, (t1 - t0, t2 - t0, t3 - t2, t3 - t0)):
                us[key].append(span * 1e-3)
    return _row(f"naive {solver}", 0.0, {**us, "step": us["solve"]}, deadline(problem, budget_us))


def measure_plant(problem: Problem, ticks: int) -> dict[str, float]:
    """Median and p99 of the harness's own per-tick time, dynamic plant.

    MuJoCo step + bookkeeping.
    """
    from qpbench.sim.harness import run

    series = run(problem, "proxsuite-native", plant="dynamic", duration=ticks * problem.dt).series
    median, p99 = _median_p99(series["plant_us"])
    return {"plant_median_us": median, "plant_p99_us": p99}


def run_perf(
    problem: Problem,
    names: list[str],
    ticks: int,
    progress: Callable[[str], None] | None = None,
    preset: str = "default",
    settings: dict[str, Any] | None = None,
    budget_us: float | None = None,
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Breakdown rows for ``names`` and the naive solvers, plus the plant's figures.

    The naive solvers only where the formulation has a naive path
    (:data:`~qpbench.experiments.catalog.NAIVE_FORMULATIONS`); elsewhere
    ``naive_ratio`` is NaN and the backends are compared with each other.

    Each of ``names`` with ``preset`` and ``settings``; ``budget_us``: the deadline of the rows'
    ``deadline_miss_pct`` (the control period by default).
    """
    rows, states, model = [], None, model_evaluator(problem)
    for name in names:
        row, states = measure_backend(problem, name, ticks, model, preset, settings, budget_us)
        rows.append(row)
        if progress:
            progress(name)
    naive = []
    if problem.formulation in NAIVE_FORMULATIONS:
        reference_states = states or measure_backend(problem, "proxsuite-native", ticks, model)[1]
        for solver in (s for s in NAIVE_SOLVERS if s in qpsolvers.available_solvers):
            naive.append(measure_naive(problem, solver, reference_states, budget_us))
            if progress:
                progress(f"naive {solver}")
    fastest_naive = min(r["tick_median_us"] for r in naive) if naive else float("nan")
    for row in rows + naive:
        row["naive_ratio"] = row["tick_median_us"] / fastest_naive
    return rows + naive, measure_plant(problem, ticks)


def fused_summary(rows: list[dict[str, Any]]) -> list[str]:
    """One line per fused backend's row (a compiled tick) with its targets' figures (issue 17).

    Its tick median and p99; ``model + internal`` (the compiled kinematics
    and DAQP's own update and solve, in the same run) and the tick's ratio
    to it; the C clock of its generated QP function; and how many times
    faster it is than the naive OSQP path.
    """
    naive = {
        row["backend"]: row["tick_median_us"] for row in rows if row["backend"].startswith("naive ")
    }
    lines = []
    for row in rows:
        if not math.isfinite(row.get("c_model_median_us", math.nan)):
            continue
        tick, floor = row["tick_median_us"], row["model_median_us"] + row["internal_median_us"]
        line = (
            f"{row['backend']}: tick median {tick:.1f} us, p99 {row['tick_p99_us']:.1f} us; model "
            f"+ internal {floor:.1f} us (tick / (model + internal) = {tick / floor:.2f}); its QP "
            f"function in C {row['c_model_median_us']:.1f} us"
        )
        if "naive osqp" in naive:
            line += f"; naive osqp tick / tick = {naive['naive osqp'] / tick:.0f}"
        lines.append(line)
    return lines
