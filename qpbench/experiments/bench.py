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

The test set is built in :mod:`qpbench.experiments.test_set`, the rows
summarized in :mod:`qpbench.experiments.bench_stats`.  Results: one CSV row
per (instance, backend, preset, mode) and a Markdown report
(:func:`qpbench.report.bench_report.report_markdown`).  :func:`export_test_set` writes the
instances as qpsolvers ``Problem`` ``.npz`` files (``qpsolvers.Problem.load``
reads them back, as does :func:`load_test_set`) and two qpbenchmark test-set
modules (:func:`write_qpbenchmark_modules`): the instances with a reference
solution, and those without (mostly infeasible), apart, so that qpbenchmark
does not count the latter against every solver.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable

import numpy as np
import qpsolvers
import scipy.sparse

from qpbench.backends.base import Status
from qpbench.backends.catalog import PRESETS as ACCURACY_PRESETS
from qpbench.backends.registry import registry
from qpbench.experiments.test_set import TestInstance
from qpbench.model.instance import Instance

#: Accuracy presets benchmarked (qpbenchmark's "settings"): every preset of the backends.
PRESETS = tuple(ACCURACY_PRESETS)
MODES = ("cold", "warm")


def objective(inst: Instance, x: np.ndarray) -> float:
    """Cost ``1/2 x^T P x + q^T x`` of (21), up to its constant."""
    return float(0.5 * x @ inst.P @ x + inst.q @ x)


def measure(
    factory: Callable[..., Any], preset: str, test_set: list[TestInstance], mode: str, repeats: int
) -> list[dict[str, Any]]:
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
            step = backend.step(item.instance, item.problem.dt)
            times[r, k] = step.solve_time_us
            if (
                r == repeats - 1
            ):  # the multipliers may be the solver's buffers: read them before its next solve
                step.primal_residual, step.dual_residual, step.duality_gap = qpsolvers_residuals(
                    item.instance, step, sparse
                )
            results.append(step)
        last = results
    return [
        _row(item, step, float(np.median(times[:, k])), preset, mode, accuracy)
        for k, (item, step) in enumerate(zip(test_set, last))
    ]


def sparse_only(solver: str) -> bool:
    """Whether qpbenchmark hands ``solver`` sparse matrices.

    qpsolvers knows it only with a sparse API.
    """
    return solver in qpsolvers.sparse_solvers and solver not in qpsolvers.dense_solvers


def qpsolvers_residuals(
    inst: Instance, step: Any, sparse: bool = False
) -> tuple[float | None, float | None, float | None]:
    """Primal residual, dual residual and duality gap of a step's x, y, z_box.

    Computed by ``qpsolvers.Solution``.

    The very code qpbenchmark uses, on the same matrices (``sparse``: CSC,
    as qpbenchmark converts them for a sparse-only solver, :func:`sparse_only`),
    so that success on an ill-conditioned instance (where the dense and the
    sparse products differ by rounding, up to ~3e-10 in the gap) is decided
    alike.  The returned x is measured even when the solver reports no
    success.  A step without multipliers keeps its own residuals.
    """
    y, z_box = step.info.get("y"), step.info.get("z_box")
    if (
        step.x is None
        or y is None
        or z_box is None
        or step.status is Status.FAILED
        or not (np.isfinite(y).all() and np.isfinite(z_box).all())
    ):  # no multipliers (daqp-compiled computes its residuals in C)
        return step.primal_residual, step.dual_residual, step.duality_gap
    P, A = (
        (scipy.sparse.csc_matrix(inst.P), scipy.sparse.csc_matrix(inst.A))
        if sparse
        else (inst.P, inst.A)
    )
    solution = qpsolvers.Solution(
        qpsolvers.Problem(P, inst.q, A=A, b=inst.b, lb=inst.lb, ub=inst.ub)
    )
    solution.x, solution.y, solution.z_box, solution.found = (
        step.x,
        np.asarray(y),
        np.asarray(z_box),
        True,
    )
    return solution.primal_residual(), solution.dual_residual(), solution.duality_gap()


def succeeded(found: bool, residuals: Iterable[float | None], tolerance: float) -> bool:
    """qpbenchmark's success: the solver found a solution.

    And every residual is strictly below ``tolerance``.
    """
    return bool(found) and all(r is not None and r < tolerance for r in residuals)


def _row(
    item: TestInstance, step: Any, runtime_us: float, preset: str, mode: str, accuracy: float
) -> dict[str, Any]:
    found = (
        bool(step.info.get("found", False)) and step.x is not None
    )  # the solver's own success (qpsolvers' found)
    residuals = [step.primal_residual, step.dual_residual, step.duality_gap]
    success = succeeded(found, residuals, accuracy)
    cost_error = qdot_error = None
    if step.x is not None and step.status is not Status.FAILED and item.reference is not None:
        cost_error = objective(item.instance, step.x) - objective(item.instance, item.reference)
        nq = item.instance.nq
        qdot_error = float(np.max(np.abs(step.x[:nq] - item.reference[:nq])))
    return {
        "instance": item.name,
        "tag": item.state.tag,
        "formulation": item.instance.formulation,
        "has_reference": item.reference is not None,
        "status": step.status.value,
        "found": found,
        "success": bool(success),
        "primal_residual": residuals[0],
        "dual_residual": residuals[1],
        "duality_gap": residuals[2],
        "runtime_us": runtime_us,
        "cost_error": cost_error,
        "qdot_error": qdot_error,
        "reason": step.reason,
        "preset": preset,
        "mode": mode,
        "accuracy": accuracy,
    }


def qp_backends() -> dict[str, Callable[..., Any]]:
    """Every available backend that solves the QP (``is_qp``), by name."""
    return {name: f for name, f in registry().available.items() if getattr(f, "is_qp", True)}


def run_benchmark(
    test_set: list[TestInstance],
    backends: dict[str, Callable[..., Any]],
    presets: Iterable[str],
    repeats: int,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Every backend x preset x mode on the whole test set; the CSV rows."""
    rows = []
    for name, factory in backends.items():
        for preset in presets:
            for mode in MODES:
                for formulation in sorted({t.instance.formulation for t in test_set}):
                    subset = [t for t in test_set if t.instance.formulation == formulation]
                    rows += [
                        {**row, "backend": name}
                        for row in measure(factory, preset, subset, mode, repeats)
                    ]
                if progress:
                    progress(f"{name} {preset} {mode}")
    return rows
