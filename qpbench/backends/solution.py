"""A QP solver's answer and how it is judged: the same for every QP backend.

- :func:`check_instance`: refuse an instance that is not a convex QP
  (non-finite data, crossed box, indefinite P) with a reason;
- :class:`SolverOutput`: a solver's raw answer in qpsolvers' conventions;
- :class:`Residuals`: qpsolvers' primal residual, dual residual and duality
  gap, in compiled C;
- :func:`step_result`: those residuals and the status rule (solved /
  inaccurate / failed) as a :class:`~qpbench.backends.base.StepResult`.

Conventions are qpsolvers': ``minimize 1/2 x^T P x + q^T x`` subject to
``A x = b`` and ``lb <= x <= ub``; dual ``y`` of the equalities and ``z_box``
of the box such that ``P x + q + A^T y + z_box = 0``.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

import casadi as ca
import numpy as np
import qpsolvers
import scipy.linalg

from qpbench.backends.base import Status, StepResult, failed
from qpbench.model.codegen import FlatEvaluator, compile_function
from qpbench.model.qp import build_residual_function

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: Words of a solver status that mean there is no usable answer (matched case-insensitively).
FAILURE_WORDS = ("infeas", "non convex", "non_cvx", "unsolved", "not_run", "error")


def check_instance(inst: "Instance", convex: bool = True) -> str:
    """Why ``inst`` is not a convex QP with finite data, or ``""`` if it is.

    Mismatched shapes (which some compiled solvers do not check and crash
    on), a non-finite entry of P, q, A or b, a NaN bound or one with
    ``lb > ub`` (a crossed box), or (with ``convex``) a P that is not
    positive semidefinite up to 1e-9 of its diagonal scale, all name the
    bad input.  An instance that :meth:`~qpbench.model.instance.Instance.certified`
    (checked by the compiled graph that built it) passes at once.
    """
    if inst.certified():
        return ""
    P, q, A, b, lb, ub = inst.P, inst.q, inst.A, inst.b, inst.lb, inst.ub
    n, m = P.shape[0], A.shape[0]
    if (P.shape, q.shape, A.shape, b.shape, lb.shape, ub.shape) != (
        (n, n),
        (n,),
        (m, n),
        (m,),
        (n,),
        (n,),
    ):
        return _shape_error(inst, n, m)
    if not math.isfinite(
        inst.qp_data()[: n * n + n + m * n + m].sum()
    ):  # P, q, A, b: one NaN or inf makes it so
        bad = next(
            name for name in ("P", "q", "A", "b") if not np.isfinite(getattr(inst, name)).all()
        )
        return f"{bad} has non-finite entries"
    if not (lb <= ub).all():  # false at a NaN bound too; infinite bounds are allowed
        i = int(np.flatnonzero(~(lb <= ub))[0])
        if np.isnan(lb[i]) or np.isnan(ub[i]):
            return f"lb or ub is NaN at x[{i}]"
        return f"infeasible box: lb > ub at x[{i}] ({lb[i]:.6g} > {ub[i]:.6g})"
    if convex:
        diagonal = P.diagonal().tolist()  # a Python max of n floats is cheaper than two numpy calls
        shifted = P.copy(order="F")
        shifted.flat[:: n + 1] += 1e-9 * (1.0 + max(max(diagonal), -min(diagonal)))
        if _potrf(shifted, lower=True, clean=False, overwrite_a=True)[1] != 0:
            smallest = float(np.linalg.eigvalsh(P).min())
            return (
                f"P is not positive semidefinite (smallest eigenvalue {smallest:.3e}): the QP is "
                "non-convex"
            )
    return ""


_potrf = scipy.linalg.lapack.dpotrf  # Cholesky without scipy's checks: a few microseconds


def _shape_error(inst: "Instance", n: int, m: int) -> str:
    """Which array of ``inst`` has the wrong shape."""
    shapes = {"P": (n, n), "q": (n,), "A": (m, n), "b": (m,), "lb": (n,), "ub": (n,)}
    name = next(k for k, shape in shapes.items() if getattr(inst, k).shape != shape)
    return f"{name} has shape {getattr(inst, name).shape}, expected {shapes[name]}"


def qp_problem(inst: "Instance") -> qpsolvers.Problem:
    """The instance as a ``qpsolvers.Problem`` (dense, box as given)."""
    return qpsolvers.Problem(inst.P, inst.q, None, None, inst.A, inst.b, inst.lb, inst.ub)


class SolverOutput(NamedTuple):
    """A solver's raw answer in qpsolvers' conventions.

    ``internal_us`` is the solver's own timing of its work this tick (update
    and solve, where it reports both), in µs; NaN where it reports none.
    """

    x: np.ndarray | None
    y: np.ndarray | None
    z_box: np.ndarray | None
    found: bool
    status: str
    iterations: int
    internal_us: float = math.nan


class Residuals:
    """qpsolvers' primal residual, dual residual and duality gap, in compiled C.

    ``Residuals()(inst, x, y, z_box)`` returns ``(r_p, r_d, gap)`` as
    ``qpsolvers.Solution`` defines them (:func:`qpbench.model.qp.build_residual_function`,
    tested against it), without building a ``qpsolvers.Problem`` every tick
    (which costs more than some solves).  One compiled function per problem
    shape, made on first use and kept by the backend.  A missing dual gives inf.
    """

    def __init__(self) -> None:
        self._functions: dict[tuple[int, int], FlatEvaluator] = {}

    def __call__(
        self, inst: "Instance", x: np.ndarray, y: np.ndarray | None, z_box: np.ndarray | None
    ) -> tuple[float, float, float]:
        m, n = inst.A.shape
        function = self._functions.get((n, m))
        if function is None:
            function = self._functions[(n, m)] = compile_function(packed_residual_function(n, m))
        if y is None or z_box is None:
            return float(function(inst.qp_data(), x, np.zeros(m), np.zeros(n))[0]), np.inf, np.inf
        out = function(inst.qp_data(), x, y, z_box)
        return float(out[0]), float(out[1]), float(out[2])


#: What :func:`step_result` computes ``(r_p, r_d, gap)`` of an answer with: a :class:`Residuals`,
#: or a function returning figures measured elsewhere (the compiled tick's).
ResidualFunction = Callable[
    ["Instance", np.ndarray, "np.ndarray | None", "np.ndarray | None"], tuple[float, float, float]
]


def packed_residual_function(n: int, m: int) -> ca.Function:
    """:func:`qpbench.model.qp.build_residual_function` with P, q, A, b, lb, ub as one input.

    The input is :meth:`Instance.qp_data`.

    One input buffer to fill per tick instead of six.
    """
    function = build_residual_function(n, m)
    data = ca.SX.sym("data", n * n + n + m * n + m + 2 * n)
    sizes = np.cumsum([0, n * n, n, m * n, m, n, n]).tolist()
    pieces = [
        ca.reshape(data[a:b], function.size_in(i))
        for i, (a, b) in enumerate(itertools.pairwise(sizes))
    ]
    x, y, z = ca.SX.sym("x", n), ca.SX.sym("y", m), ca.SX.sym("z_box", n)
    return ca.Function(
        f"{function.name()}_packed",
        [data, x, y, z],
        function.call([*pieces, x, y, z]),
        ["data", "x", "y", "z_box"],
        function.name_out(),
    )


def residuals(
    inst: "Instance", x: np.ndarray, y: np.ndarray | None, z_box: np.ndarray | None
) -> tuple[float, float, float]:
    """:class:`Residuals` for a one-off call (compiles or loads the function each time)."""
    return Residuals()(inst, x, y, z_box)


def step_result(
    inst: "Instance",
    out: SolverOutput,
    accuracy: float,
    solve_time_us: float,
    name: str,
    info: dict[str, Any] | None = None,
    residuals: ResidualFunction | None = None,
) -> StepResult:
    """Residuals and status of a solver's answer, as a :class:`StepResult`.

    Status rule (the same for every QP backend):

    - **failed** when there is no finite x, or the solver does not report
      success and its status names an infeasible / non-convex / unsolved
      problem or an error (qdot = 0);
    - **solved** when the solver reports success and the primal residual,
      dual residual and duality gap (qpsolvers' definitions, :class:`Residuals`)
      are all at most ``accuracy``;
    - **inaccurate** otherwise (the solver did not converge, or its
      residuals exceed ``accuracy``), with the reason.
    """
    x, status = out.x, out.status
    if x is not None:
        x = np.array(
            x, dtype=float
        )  # the solver's array may be its own buffer, overwritten by its next solve
    if x is None or not math.isfinite(x.sum()):  # one NaN or inf makes the sum so
        return failed(
            f"{name}: no solution ({status or 'the solver gave no status'})", solve_time_us
        )
    if not out.found and any(word in status.lower() for word in FAILURE_WORDS):
        return failed(f"{name}: {status}", solve_time_us)
    rp, rd, gap = (residuals or Residuals())(inst, x, out.y, out.z_box)
    if not out.found:
        verdict, reason = (
            Status.INACCURATE,
            f"{name}: {status or 'no success reported'} (primal residual {rp:.1e})",
        )
    elif max(rp, rd, gap) > accuracy:
        verdict = Status.INACCURATE
        reason = (
            f"{name}: residuals above {accuracy:g}: primal {rp:.1e}, dual {rd:.1e}, gap {gap:.1e}"
        )
    else:
        verdict, reason = Status.SOLVED, ""
    info = {} if info is None else info
    info["found"] = bool(
        out.found
    )  # the solver's own success (qpsolvers' and qpbenchmark's "found")
    info["y"], info["z_box"] = (
        out.y,
        out.z_box,
    )  # the multipliers, valid until the backend's next step
    return StepResult(
        qdot=x[: inst.nq],
        status=verdict,
        solve_time_us=solve_time_us,
        iterations=out.iterations,
        primal_residual=rp,
        dual_residual=rd,
        duality_gap=gap,
        reason=reason,
        x=x,
        info=info,
    )
