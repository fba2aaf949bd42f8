"""Instance benchmark: a test set of (22) instances solved by every QP backend.

The qpbenchmark way, on the QPs themselves rather than in closed loop:

1. :func:`collect_states` takes ``n`` seeded states along a closed-loop run
   of the scenario, plus perturbed ones that are off the trocar, near a
   singularity or push against the joint box;
2. every state becomes an instance in each formulation (:func:`build_test_set`),
   with its diagnostics and a high-accuracy reference solution;
3. every QP backend solves every instance, at every accuracy preset, cold
   (reset before each instance) and warm (instances in sequence, each solve
   started from the previous one), each solve repeated to take a median time
   (:func:`run_benchmark`);
4. success by qpbenchmark's rule (:func:`succeeded`): the solver reported
   success (``found``) and the primal residual, dual residual and duality gap
   are each strictly below the tolerance; the tolerance is the backend's
   accuracy at that preset (``Backend.accuracy``: 1e-3, 1e-6, 1e-9 for
   ``low``, ``mid``, ``high``; the solver's own default accuracy for
   ``default``, ``docs/backends.md``), and qpbenchmark's own
   (:data:`QPBENCHMARK_TOLERANCE`: 1 at ``default``) in the report's
   qpbenchmark section.

Results: one CSV row per (instance, backend, settings, mode) and a Markdown
report (:func:`report_markdown`).  :func:`export_test_set` writes the
instances as qpsolvers ``Problem`` ``.npz`` files (``qpsolvers.Problem.load``
reads them back, as does :func:`load_test_set`) and two qpbenchmark test-set
modules (:func:`write_qpbenchmark_modules`): the instances with a reference
solution, and those without (mostly infeasible), apart, so that qpbenchmark
does not count the latter against every solver.
"""

from __future__ import annotations

import csv
import io
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import qpsolvers
import scipy.sparse

from qpbench.backends.base import Status
from qpbench.backends.registry import registry
from qpbench.model.instance import Instance, SingularConfiguration
from qpbench.model.problem import Problem

#: Accuracy presets benchmarked (qpbenchmark's settings).
SETTINGS = ("default", "low", "mid", "high")
#: qpbenchmark's name of each preset, and its tolerance on every residual (``TestSet.define_tolerances``).
QPBENCHMARK_SETTINGS = {"default": "default", "low": "low_accuracy", "mid": "mid_accuracy", "high": "high_accuracy"}
QPBENCHMARK_TOLERANCE = {"default": 1.0, "low": 1e-3, "mid": 1e-6, "high": 1e-9}
#: qpbenchmark's time limit (s), the runtime it counts for a solve that found no solution.
TIME_LIMIT_S = 10.0
#: Shift of qpbenchmark's shifted geometric mean of runtimes, in seconds (its ``sh = 10``).
GEOMETRIC_SHIFT_S = 10.0
MODES = ("cold", "warm")

CSV_FIELDS = (
    "instance", "tag", "formulation", "has_reference", "backend", "settings", "mode", "status", "found", "success",
    "accuracy", "primal_residual", "dual_residual", "duality_gap", "runtime_us", "cost_error", "qdot_error", "reason",
)


@dataclass(frozen=True)
class State:
    """A state of the robot at which an instance is built.

    ``rcm`` is the trocar and ``target_shift`` moves the desired trajectory
    (both in m): perturbed states use them to leave the closed loop's path.
    """

    index: int
    tag: str  # "loop", "off_trocar", "near_singular", "bound_active"
    q: np.ndarray
    t: float
    rcm: np.ndarray
    target_shift: np.ndarray

    def apply(self, problem: Problem) -> Problem:
        """``problem`` with this state's trocar and shifted trajectory."""
        return replace(problem, rcm=self.rcm, trajectory=problem.trajectory.shifted(self.target_shift))


@dataclass(frozen=True)
class TestInstance:
    """One instance of the test set, with its diagnostics and reference solution."""

    name: str
    state: State
    problem: Problem
    instance: Instance
    diagnostics: dict[str, Any]
    reference: np.ndarray | None  # high-accuracy x; None where (22) is infeasible

    def as_qpsolvers(self) -> qpsolvers.Problem:
        """The instance as a qpsolvers problem."""
        i = self.instance
        return qpsolvers.Problem(i.P, i.q, A=i.A, b=i.b, lb=i.lb, ub=i.ub)


def collect_states(problem: Problem, n: int, seed: int, backend: str = "proxsuite",
                   duration: float | None = None) -> list[State]:
    """``n`` states: 70% along a closed-loop run, 10% of each perturbed kind.

    - ``loop``: evenly spaced ticks of a dynamic-plant run of ``problem``
      (over ``duration`` s, default the scenario's);
    - ``off_trocar``: a loop state with the trocar moved 1-5 mm off the shaft;
    - ``near_singular``: the lowest-mu configurations of a seeded random pool,
      the trocar on their shaft and the target 2 mm from their tip;
    - ``bound_active``: a loop state whose target is moved 5-50 cm away, kept
      only where the reference solution has a bound active and exists.
    """
    from qpbench.sim.harness import run

    rng = np.random.default_rng(seed)
    n_loop = max(1, n - 3 * (n // 10))
    series = run(problem, backend, plant="dynamic", seed=seed, duration=duration).series
    ticks = np.linspace(0, len(series["t"]) - 1, n_loop).astype(int)
    zero = np.zeros(3)
    loop = [State(i, "loop", series["q"][k].copy(), float(series["t"][k]), problem.rcm, zero) for i, k in enumerate(ticks)]
    extra = n - n_loop
    counts = {"off_trocar": extra - 2 * (extra // 3), "near_singular": extra // 3, "bound_active": extra // 3}
    states = loop + _off_trocar(loop, counts["off_trocar"], rng)
    states += _near_singular(problem, counts["near_singular"], rng)
    states += _bound_active(problem, loop, counts["bound_active"], rng)
    return [replace(s, index=i) for i, s in enumerate(states)]


def _off_trocar(loop: list[State], count: int, rng: np.random.Generator) -> list[State]:
    picked = [loop[int(k)] for k in rng.integers(len(loop), size=count)]
    shifts = rng.normal(size=(count, 3))
    shifts *= (rng.uniform(1e-3, 5e-3, size=count) / np.linalg.norm(shifts, axis=1))[:, None]
    return [replace(s, tag="off_trocar", rcm=s.rcm + d) for s, d in zip(picked, shifts)]


def _near_singular(problem: Problem, count: int, rng: np.random.Generator) -> list[State]:
    pool = rng.uniform(0.9 * problem.q_min, 0.9 * problem.q_max, size=(40 * max(count, 1), problem.nq))
    kin = [problem.kinematics(q, problem.rcm) for q in pool]
    order = np.argsort([k["mu"] for k in kin])
    states = []
    for i in order[:count]:
        k, (X_d, _) = kin[i], problem.target(0.0)
        axis = (k["tip"] - k["wrist"]) / problem.kinematics.d
        states.append(State(0, "near_singular", pool[i], 0.0, k["tip"] - 0.12 * axis, k["tip"] + 2e-3 - X_d))
    return states


def _bound_active(problem: Problem, loop: list[State], count: int, rng: np.random.Generator) -> list[State]:
    """Loop states with the target moved just inside the edge of feasibility, where the box binds.

    With hard tip and RCM equalities, (22) goes from "no bound active" to
    infeasible over a narrow range of target distances; a bisection on the
    distance finds the edge, and the state just inside it is kept when its
    reference solution has an active bound.
    """
    condensed = problem.with_formulation("condensed")
    states: list[State] = []
    for _ in range(5 * max(count, 1)):
        if len(states) == count:
            break
        base = loop[int(rng.integers(len(loop)))]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)

        def solve(distance: float, base: State = base, direction: np.ndarray = direction) -> tuple[State, Instance, np.ndarray | None]:
            state = replace(base, tag="bound_active", target_shift=distance * direction)
            inst = state.apply(condensed).instance(state.q, state.t)
            return state, inst, reference_solution(inst)

        feasible, infeasible = 0.0, 1.0
        for _ in range(30):
            middle = 0.5 * (feasible + infeasible)
            feasible, infeasible = (middle, infeasible) if solve(middle)[2] is not None else (feasible, middle)
        state, inst, x = solve(feasible)
        if x is not None and min(np.min(x - inst.lb), np.min(inst.ub - x)) < 1e-7:
            states.append(state)
    return states


def reference_solution(inst: Instance) -> np.ndarray | None:
    """High-accuracy x by Clarabel (1e-10), checked; None if (22) is infeasible there."""
    problem = qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b, lb=inst.lb, ub=inst.ub)
    with warnings.catch_warnings():  # infeasible instances are expected here
        warnings.simplefilter("ignore")
        solution = qpsolvers.solve_problem(problem, solver="clarabel", tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                                           tol_feas=1e-10)
    if not solution.found or solution.primal_residual() > 1e-7:
        return None
    return solution.x


def build_test_set(problem: Problem, states: list[State], formulations: Iterable[str]) -> list[TestInstance]:
    """Every state as an instance of each formulation, with diagnostics and reference."""
    test_set = []
    for formulation in formulations:
        variant = problem.with_formulation(formulation)
        for state in states:
            at_state = state.apply(variant)
            try:
                inst = at_state.instance(state.q, state.t)
            except SingularConfiguration:
                continue
            name = f"{problem.name}_{formulation}_{state.index:04d}_{state.tag}"
            test_set.append(TestInstance(name, state, at_state, inst, inst.diagnostics(), reference_solution(inst)))
    return test_set


def objective(inst: Instance, x: np.ndarray) -> float:
    """Cost ``1/2 x^T P x + q^T x`` of (21), up to its constant."""
    return float(0.5 * x @ inst.P @ x + inst.q @ x)


def measure(factory: Callable[..., Any], preset: str, test_set: list[TestInstance], mode: str,
            repeats: int) -> list[dict[str, Any]]:
    """Solve ``test_set`` ``repeats`` times in ``mode``; one row per instance (median time)."""
    times = np.zeros((repeats, len(test_set)))
    last, accuracy = [], 0.0
    for r in range(repeats):
        backend = factory(preset=preset)
        accuracy, sparse = backend.accuracy, sparse_only(getattr(backend, "solver", ""))
        results = []
        for k, item in enumerate(test_set):
            if mode == "cold" or k == 0:
                backend.reset(item.problem, item.state.q)
            step = backend.step(item.instance, 1e-3)
            times[r, k] = step.solve_time_us
            if r == repeats - 1:  # the multipliers may be the solver's buffers: read them before its next solve
                step.primal_residual, step.dual_residual, step.duality_gap = qpsolvers_residuals(item.instance, step, sparse)
            results.append(step)
        last = results
    return [_row(item, step, float(np.median(times[:, k])), preset, mode, accuracy) for k, (item, step) in
            enumerate(zip(test_set, last))]


def sparse_only(solver: str) -> bool:
    """Whether qpbenchmark hands ``solver`` sparse matrices (qpsolvers knows it only with a sparse API)."""
    return solver in qpsolvers.sparse_solvers and solver not in qpsolvers.dense_solvers


def qpsolvers_residuals(inst: Instance, step: Any, sparse: bool = False) -> tuple[float | None, float | None, float | None]:
    """Primal residual, dual residual and duality gap of a step's x, y, z_box, computed by ``qpsolvers.Solution``.

    The very code qpbenchmark uses, on the same matrices (``sparse``: CSC,
    as qpbenchmark converts them for a sparse-only solver, :func:`sparse_only`),
    so that success on an ill-conditioned instance (where the dense and the
    sparse products differ by rounding, up to ~3e-10 in the gap) is decided
    alike.  The returned x is measured even when the solver reports no
    success.  A step without multipliers keeps its own residuals.
    """
    y, z_box = step.info.get("y"), step.info.get("z_box")
    if step.x is None or y is None or z_box is None or step.status is Status.FAILED or not (
        np.isfinite(y).all() and np.isfinite(z_box).all()
    ):  # no multipliers (daqp-compiled computes its residuals in C)
        return step.primal_residual, step.dual_residual, step.duality_gap
    P, A = (scipy.sparse.csc_matrix(inst.P), scipy.sparse.csc_matrix(inst.A)) if sparse else (inst.P, inst.A)
    solution = qpsolvers.Solution(qpsolvers.Problem(P, inst.q, A=A, b=inst.b, lb=inst.lb, ub=inst.ub))
    solution.x, solution.y, solution.z_box, solution.found = step.x, np.asarray(y), np.asarray(z_box), True
    return solution.primal_residual(), solution.dual_residual(), solution.duality_gap()


def succeeded(found: bool, residuals: Iterable[float | None], tolerance: float) -> bool:
    """qpbenchmark's success: the solver found a solution and every residual is strictly below ``tolerance``."""
    return bool(found) and all(r is not None and r < tolerance for r in residuals)


def _row(item: TestInstance, step: Any, runtime_us: float, preset: str, mode: str, accuracy: float) -> dict[str, Any]:
    found = bool(step.info.get("found", False)) and step.x is not None  # the solver's own success (qpsolvers' found)
    residuals = [step.primal_residual, step.dual_residual, step.duality_gap]
    success = succeeded(found, residuals, accuracy)
    cost_error = qdot_error = None
    if step.x is not None and step.status is not Status.FAILED and item.reference is not None:
        cost_error = objective(item.instance, step.x) - objective(item.instance, item.reference)
        nq = item.instance.nq
        qdot_error = float(np.max(np.abs(step.x[:nq] - item.reference[:nq])))
    return {
        "instance": item.name, "tag": item.state.tag, "formulation": item.instance.formulation,
        "has_reference": item.reference is not None,
        "status": step.status.value, "found": found, "success": bool(success),
        "primal_residual": residuals[0], "dual_residual": residuals[1], "duality_gap": residuals[2],
        "runtime_us": runtime_us, "cost_error": cost_error, "qdot_error": qdot_error,
        "reason": step.reason, "settings": preset, "mode": mode, "accuracy": accuracy,
    }


def qp_backends() -> dict[str, Callable[..., Any]]:
    """Every available backend that solves the QP (``is_qp``), by name."""
    return {name: f for name, f in registry().available.items() if getattr(f, "is_qp", True)}


def run_benchmark(test_set: list[TestInstance], backends: dict[str, Callable[..., Any]], presets: Iterable[str],
                  repeats: int, progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Every backend x preset x mode on the whole test set; the CSV rows."""
    rows = []
    for name, factory in backends.items():
        for preset in presets:
            for mode in MODES:
                for formulation in sorted({t.instance.formulation for t in test_set}):
                    subset = [t for t in test_set if t.instance.formulation == formulation]
                    rows += [{**row, "backend": name} for row in measure(factory, preset, subset, mode, repeats)]
                if progress:
                    progress(f"{name} {preset} {mode}")
    return rows


def rows_to_csv(rows: list[dict[str, Any]]) -> str:
    """The benchmark rows as CSV (empty cells for undefined values)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS)
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row[k] for k in CSV_FIELDS})
    return buffer.getvalue()


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Rows of a benchmark CSV, with numbers and booleans parsed."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        for key in ("accuracy", "primal_residual", "dual_residual", "duality_gap", "runtime_us", "cost_error", "qdot_error"):
            row[key] = float(row[key]) if row[key] != "" else None
        for key in ("found", "success", "has_reference"):
            row[key] = row[key] == "True"
    return rows


def shifted_geometric_mean(values: np.ndarray, shift: float = GEOMETRIC_SHIFT_S) -> float:
    """``exp(mean(log(v + shift))) - shift``, qpbenchmark's ``shgeom``."""
    return float(np.exp(np.mean(np.log(np.asarray(values) + shift))) - shift)


def sgm_ratios(rows: list[dict[str, Any]]) -> dict[str, float]:
    """qpbenchmark's runtime score of each backend in ``rows`` (one settings): its shifted geometric mean over the
    solves, runtimes in s, a solve that found no solution counted as :data:`TIME_LIMIT_S`, shift
    :data:`GEOMETRIC_SHIFT_S`, divided by the best backend's."""
    means = {}
    for backend in dict.fromkeys(r["backend"] for r in rows):
        runtimes = [r["runtime_us"] * 1e-6 if r["found"] else TIME_LIMIT_S for r in rows if r["backend"] == backend]
        means[backend] = shifted_geometric_mean(np.array(runtimes))
    best = min(means.values())
    return {backend: mean / best for backend, mean in means.items()}


def _rate(flags: Iterable[bool]) -> float | None:
    """Percentage of true ``flags``; None for none."""
    flags = list(flags)
    return 100.0 * float(np.mean(flags)) if flags else None


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (formulation, backend, settings, mode): success rates, runtimes, residual percentiles.

    ``success_rate`` is over every instance of the formulation, ``success_ref_rate`` over those with a
    reference solution; ``runtime_sgm_ratio`` is :func:`sgm_ratios` among the backends of the same
    (formulation, settings, mode).
    """
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["formulation"], row["backend"], row["settings"], row["mode"]), []).append(row)
    sections: dict[tuple, list[dict[str, Any]]] = {}
    for (formulation, _, settings, mode), group in groups.items():
        sections.setdefault((formulation, settings, mode), []).extend(group)
    ratios = {key: sgm_ratios(section) for key, section in sections.items()}
    table = []
    for (formulation, backend, settings, mode), group in groups.items():
        runtime = np.array([r["runtime_us"] for r in group])
        primal = np.array([r["primal_residual"] if r["primal_residual"] is not None else np.inf for r in group])
        with np.errstate(invalid="ignore"):  # percentiles between two infinite residuals are undefined (shown as -)
            primal_p50, primal_p95 = np.percentile(primal, 50), np.percentile(primal, 95)
        errors = [r["qdot_error"] for r in group if r["qdot_error"] is not None]
        table.append({
            "formulation": formulation, "backend": backend, "settings": settings, "mode": mode,
            "instances": len(group), "success_rate": _rate(r["success"] for r in group),
            "success_ref_rate": _rate(r["success"] for r in group if r["has_reference"]),
            "found_rate": _rate(r["found"] for r in group),
            "runtime_median_us": float(np.median(runtime)), "runtime_p95_us": float(np.percentile(runtime, 95)),
            "runtime_sgm_ratio": ratios[formulation, settings, mode][backend],
            "primal_residual_p50": float(primal_p50), "primal_residual_p95": float(primal_p95),
            "qdot_error_p95": float(np.percentile(errors, 95)) if errors else None,
        })
    return table


def qpbenchmark_view(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """What qpbenchmark reports for the exported test set with a reference, from qpbench's own rows.

    The cold rows of the backends through qpsolvers (``qpsolvers:NAME``, the
    solvers qpbenchmark runs) on the instances with a reference, all
    formulations together; per (solver, settings) qpbenchmark's success
    rate (its tolerances, :data:`QPBENCHMARK_TOLERANCE`) and its runtime
    score (:func:`sgm_ratios` among these solvers).
    """
    chosen = [r for r in rows if r["mode"] == "cold" and r["has_reference"] and r["backend"].startswith("qpsolvers:")]
    view = []
    for settings in [s for s in SETTINGS if any(r["settings"] == s for r in chosen)]:
        at = [r for r in chosen if r["settings"] == settings]
        ratios = sgm_ratios(at)
        for backend in ratios:
            mine = [r for r in at if r["backend"] == backend]
            success = [succeeded(r["found"], (r["primal_residual"], r["dual_residual"], r["duality_gap"]),
                                 QPBENCHMARK_TOLERANCE[settings]) for r in mine]
            view.append({"solver": backend.partition(":")[2], "settings": QPBENCHMARK_SETTINGS[settings],
                         "problems": len(mine), "success_rate": _rate(success), "runtime_sgm_ratio": ratios[backend]})
    return view


