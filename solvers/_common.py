"""What every QP backend in ``solvers/`` does the same way, written once.

A private module (``_*.py`` is not a backend), imported by the solver
modules as ``from qpbench.solvers import _common``.

- :data:`TOLERANCES`: the keywords through which each solver takes the
  accuracy presets of :data:`qpbench.backend.PRESETS` (one table, used by
  the qpsolvers flavours and by the native ones alike);
- :func:`check_instance`: refuse an instance that is not a convex QP
  (non-finite data, crossed box, indefinite P) with a reason;
- :func:`step_result`: residuals through qpsolvers' ``Solution`` and the
  status rule (solved / inaccurate / failed);
- :class:`CscPattern`, :class:`RowStack`: fixed sparsity patterns, so that
  persistent solvers are updated in place and never re-analysed;
- :class:`PersistentBackend`: a solver object created at the first step
  after ``reset`` and updated each tick;
- :func:`trocar_rollout`, :func:`trocar_states`: states on the trocar along
  a scenario (a run, or seeded samples of it), for the tolerance tests and
  the latency benchmark.

Conventions are qpsolvers': ``minimize 1/2 x^T P x + q^T x`` subject to
``A x = b`` and ``lb <= x <= ub``; dual ``y`` of the equalities and ``z_box``
of the box such that ``P x + q + A^T y + z_box = 0``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Mapping, NamedTuple

import casadi as ca
import numpy as np
import qpsolvers
import scipy.linalg
import scipy.sparse as sp

from qpbench.backend import PRESETS, Backend, Status, StepResult, Timer, failed
from qpbench.codegen import FlatEvaluator, compile_function
from qpbench.problem import qp_data_layout
from qpbench.qp import build_residual_function

if TYPE_CHECKING:
    from qpbench.problem import Instance, Problem


@dataclass(frozen=True)
class Keywords:
    """How a solver takes an accuracy: keywords set to eps_abs, to eps_rel (0), extras.

    ``default`` is the absolute accuracy the solver's own defaults aim at;
    it is the status threshold of preset ``default``.
    """

    abs: tuple[str, ...]
    rel: tuple[str, ...] = ()
    default: float = 1e-6
    extra: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


#: Preset keywords per solver, by qpsolvers name (qpbenchmark's choices:
#: absolute tolerance eps, relative tolerance 0).  Native backends use the
#: same solver settings under the same names.
TOLERANCES: Mapping[str, Keywords] = MappingProxyType(
    {
        # OSQP's default rule is eps_abs + eps_rel * (data norm), 1e-3 each: residuals reach ~3e-3 on (22).
        "osqp": Keywords(abs=("eps_abs",), rel=("eps_rel",), default=1e-2),
        # ProxQP ignores its duality-gap tolerances unless asked to check the gap.
        "proxqp": Keywords(
            abs=("eps_abs", "eps_duality_gap_abs"),
            rel=("eps_rel", "eps_duality_gap_rel"),
            default=1e-5,
            extra=MappingProxyType({"check_duality_gap": True}),
        ),
        "clarabel": Keywords(abs=("tol_feas", "tol_gap_abs"), rel=("tol_gap_rel",), default=1e-8),
        "piqp": Keywords(abs=("eps_abs", "eps_duality_gap_abs"), rel=("eps_rel", "eps_duality_gap_rel"), default=1e-8),
        "daqp": Keywords(abs=("primal_tol", "dual_tol"), default=1e-6),
        # Goldfarb-Idnani dual active set: a direct method without tolerance settings.
        "quadprog": Keywords(abs=(), default=1e-9),
        "highs": Keywords(abs=("primal_feasibility_tolerance", "dual_feasibility_tolerance"), default=1e-7),
        "qpalm": Keywords(abs=("eps_abs",), rel=("eps_rel",), default=1e-4),
        "scs": Keywords(abs=("eps_abs",), rel=("eps_rel",), default=1e-4),
        "cvxopt": Keywords(abs=("feastol",), default=1e-7),
        "ecos": Keywords(abs=("feastol",), default=1e-8),
        "gurobi": Keywords(abs=("FeasibilityTol", "OptimalityTol"), default=1e-6),
    }
)

#: Status threshold at preset ``default`` for a solver missing from :data:`TOLERANCES`.
UNKNOWN_DEFAULT_ACCURACY = 1e-6

#: Words of a solver status that mean there is no usable answer (matched case-insensitively).
FAILURE_WORDS = ("infeas", "non convex", "non_cvx", "unsolved", "not_run", "error")


def default_accuracy(solver: str) -> float:
    """Absolute accuracy that ``solver``'s default settings aim at."""
    keywords = TOLERANCES.get(solver)
    return UNKNOWN_DEFAULT_ACCURACY if keywords is None else keywords.default


def solver_options(solver: str, preset: str) -> dict[str, Any]:
    """Solver keywords of ``preset`` for ``solver`` (empty for ``default``).

    Raises ``ValueError`` for a preset other than ``default`` on a solver
    whose tolerance keywords are not in :data:`TOLERANCES`.
    """
    eps = PRESETS[preset]
    if eps is None:
        return {}
    if solver not in TOLERANCES:
        raise ValueError(f"solver {solver!r} has no known tolerance keywords: use preset 'default' and options")
    keywords = TOLERANCES[solver]
    return {**{k: eps for k in keywords.abs}, **{k: 0.0 for k in keywords.rel}, **keywords.extra}


def check_instance(inst: "Instance", convex: bool = True) -> str:
    """Why ``inst`` is not a convex QP with finite data, or ``""`` if it is.

    Mismatched shapes (which some compiled solvers do not check and crash
    on), a non-finite entry of P, q, A or b, a NaN bound or one with
    ``lb > ub`` (a crossed box), or (with ``convex``) a P that is not
    positive semidefinite up to 1e-9 of its diagonal scale, all name the
    bad input.  An instance that :meth:`~qpbench.problem.Instance.certified`
    (checked by the compiled graph that built it) passes at once.
    """
    if inst.certified():
        return ""
    P, q, A, b, lb, ub = inst.P, inst.q, inst.A, inst.b, inst.lb, inst.ub
    n, m = P.shape[0], A.shape[0]
    if (P.shape, q.shape, A.shape, b.shape, lb.shape, ub.shape) != ((n, n), (n,), (m, n), (m,), (n,), (n,)):
        return _shape_error(inst, n, m)
    if not math.isfinite(inst.qp_data()[: n * n + n + m * n + m].sum()):  # P, q, A, b: one NaN or inf makes it so
        bad = next(name for name in ("P", "q", "A", "b") if not np.isfinite(getattr(inst, name)).all())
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
            return f"P is not positive semidefinite (smallest eigenvalue {smallest:.3e}): the QP is non-convex"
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
    ``qpsolvers.Solution`` defines them (:func:`qpbench.qp.build_residual_function`,
    tested against it), without building a ``qpsolvers.Problem`` every tick
    (which costs more than some solves).  One compiled function per problem
    shape, made on first use and kept by the backend.  A missing dual gives inf.
    """

    def __init__(self) -> None:
        self._functions: dict[tuple[int, int], FlatEvaluator] = {}

    def __call__(self, inst: "Instance", x: np.ndarray, y: np.ndarray | None,
                 z_box: np.ndarray | None) -> tuple[float, float, float]:
        m, n = inst.A.shape
        function = self._functions.get((n, m))
        if function is None:
            function = self._functions[(n, m)] = compile_function(packed_residual_function(n, m))
        if y is None or z_box is None:
            return float(function(inst.qp_data(), x, np.zeros(m), np.zeros(n))[0]), np.inf, np.inf
        out = function(inst.qp_data(), x, y, z_box)
        return float(out[0]), float(out[1]), float(out[2])


def packed_residual_function(n: int, m: int) -> ca.Function:
    """:func:`qpbench.qp.build_residual_function` with P, q, A, b, lb, ub as one input, :meth:`Instance.qp_data`.

    One input buffer to fill per tick instead of six.
    """
    function = build_residual_function(n, m)
    data = ca.SX.sym("data", n * n + n + m * n + m + 2 * n)
    sizes = np.cumsum([0, n * n, n, m * n, m, n, n]).tolist()
    pieces = [ca.reshape(data[a:b], function.size_in(i)) for i, (a, b) in enumerate(itertools.pairwise(sizes))]
    x, y, z = ca.SX.sym("x", n), ca.SX.sym("y", m), ca.SX.sym("z_box", n)
    return ca.Function(f"{function.name()}_packed", [data, x, y, z], function.call([*pieces, x, y, z]),
                       ["data", "x", "y", "z_box"], function.name_out())


def residuals(inst: "Instance", x: np.ndarray, y: np.ndarray | None, z_box: np.ndarray | None) -> tuple[float, float, float]:
    """:class:`Residuals` for a one-off call (compiles or loads the function each time)."""
    return Residuals()(inst, x, y, z_box)


def step_result(
    inst: "Instance",
    out: SolverOutput,
    accuracy: float,
    solve_time_us: float,
    name: str,
    info: dict[str, Any] | None = None,
    residuals: Residuals | None = None,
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
        x = np.array(x, dtype=float)  # the solver's array may be its own buffer, overwritten by its next solve
    if x is None or not math.isfinite(x.sum()):  # one NaN or inf makes the sum so
        return failed(f"{name}: no solution ({status or 'the solver gave no status'})", solve_time_us)
    if not out.found and any(word in status.lower() for word in FAILURE_WORDS):
        return failed(f"{name}: {status}", solve_time_us)
    rp, rd, gap = (residuals or Residuals())(inst, x, out.y, out.z_box)
    if not out.found:
        verdict, reason = Status.INACCURATE, f"{name}: {status or 'no success reported'} (primal residual {rp:.1e})"
    elif max(rp, rd, gap) > accuracy:
        verdict = Status.INACCURATE
        reason = f"{name}: residuals above {accuracy:g}: primal {rp:.1e}, dual {rd:.1e}, gap {gap:.1e}"
    else:
        verdict, reason = Status.SOLVED, ""
    return StepResult(
        qdot=x[:7], status=verdict, solve_time_us=solve_time_us, iterations=out.iterations,
        primal_residual=rp, dual_residual=rd, duality_gap=gap, reason=reason, x=x, info=info or {},
    )


class CscPattern:
    """A fixed CSC sparsity pattern: every True entry of ``mask`` is stored, zero or not.

    Solvers that update values in place (OSQP ``update(Px=..., Ax=...)``,
    Clarabel ``update``) need the pattern never to change, so a dense block
    is stored in full even where a value happens to be 0.
    """

    def __init__(self, mask: np.ndarray) -> None:
        cols, rows = np.nonzero(mask.T)  # column-major order, rows sorted within a column
        self.rows, self.cols = rows, cols
        self.indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))])
        self.shape = mask.shape
        #: Where each stored entry sits in the column-major vector of the matrix.
        self.positions = cols * mask.shape[0] + rows

    @classmethod
    def upper(cls, mask: np.ndarray) -> "CscPattern":
        """The upper triangle of a symmetric matrix's ``mask`` (OSQP and Clarabel take P this way)."""
        return cls(np.triu(mask))

    def values(self, M: np.ndarray) -> np.ndarray:
        """The stored values of dense ``M``, in CSC order.

        One ``take`` from M's column-major vector, a view for the
        column-major arrays of an :class:`~qpbench.problem.Instance`.
        """
        return M.ravel(order="F").take(self.positions)

    def matrix(self, M: np.ndarray) -> sp.csc_matrix:
        """Dense ``M`` as a CSC matrix with this pattern."""
        return sp.csc_matrix((self.values(M), self.rows, self.indptr), shape=self.shape)


class RowStack:
    """The constraint matrix ``[A; D]``: A (m x n, nonzero where ``A_mask``), D a constant signed selection.

    Solvers without a native box take the bounds as rows: D has one row
    ``sign * e_i`` per entry of ``index``.  The pattern is fixed at creation.
    """

    def __init__(self, A_mask: np.ndarray, index: np.ndarray, sign: np.ndarray) -> None:
        m, n = A_mask.shape
        self.m = m
        self.D = D = np.zeros((len(index), n))
        D[np.arange(len(index)), index] = sign
        self.pattern = CscPattern(np.vstack([A_mask, D != 0]))
        rows, cols = self.pattern.rows, self.pattern.cols
        from_D = np.flatnonzero(rows >= m)
        self._from_A = np.flatnonzero(rows < m)
        self._A_positions = cols[self._from_A] * m + rows[self._from_A]  # where they sit in vec(A)
        self._values = np.zeros(len(rows))
        self._values[from_D] = D[rows[from_D] - m, cols[from_D]]

    def values(self, A: np.ndarray) -> np.ndarray:
        """Stored values of ``[A; D]`` in CSC order (a buffer that the next call overwrites)."""
        self._values.put(self._from_A, A.ravel(order="F").take(self._A_positions))
        return self._values

    def box_duals(self, z_D: np.ndarray) -> np.ndarray:
        """The duals of the bounds, ``D^T z_D``, from the duals ``z_D`` of the rows of D (qpsolvers' ``z_box``)."""
        return self.D.T @ z_D

    def matrix(self, A: np.ndarray) -> sp.csc_matrix:
        """``[A; D]`` as a CSC matrix."""
        pattern = self.pattern
        return sp.csc_matrix((self.values(A).copy(), pattern.rows, pattern.indptr), shape=pattern.shape)


class PersistentBackend(Backend):
    """A QP backend keeping one solver object across control ticks.

    The object is created at the first step after :meth:`reset` (and again
    whenever the instance's shape or the set of finite bounds changes, or
    after a failed step), then updated in place each tick.  Subclasses set
    ``solver`` (the :data:`TOLERANCES` key) and implement :meth:`_setup`,
    :meth:`_update` and :meth:`_solve`; the solve time covers those three.
    ``StepResult.info["setup"]`` says whether the tick (re)built the object,
    ``info["internal_us"]`` is the solver's own timing (:class:`SolverOutput`).
    """

    solver: ClassVar[str] = ""
    defaults: ClassVar[dict[str, Any]] = {"options": None}

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        self.options = {**solver_options(self.solver, preset), **(self.settings["options"] or {})}
        self._layout: tuple | None = None
        self._residuals = Residuals()

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Drop the solver object: the next step creates it."""
        super().reset(problem, q)
        self._layout = None

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """Update (or create) the solver object, solve, and classify the answer."""
        reason = check_instance(inst)
        if reason:
            return failed(f"{self.name}: {reason}")
        layout = inst.layout()
        fresh, self._layout = layout != self._layout, None  # stays None if this tick raises or fails
        with Timer() as timer:
            if fresh:
                self._setup(inst)
            else:
                fresh = self._update(inst)
            out = self._solve()
        info = {"setup": fresh, "internal_us": out.internal_us}
        result = step_result(inst, out, self.accuracy, timer.us, self.name, info, self._residuals)
        if result.ok:
            self._layout = layout
        return result

    def _setup(self, inst: "Instance") -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _update(self, inst: "Instance") -> bool:  # pragma: no cover - abstract
        """Load the new data into the solver object; True if it had to be rebuilt instead."""
        raise NotImplementedError

    def _solve(self) -> SolverOutput:  # pragma: no cover - abstract
        raise NotImplementedError


def gather(inst: "Instance", parts: list[tuple[str, np.ndarray | None]]) -> np.ndarray:
    """Positions in :meth:`~qpbench.problem.Instance.qp_data` of the entries ``parts``, concatenated.

    ``parts`` is a list of ``(name, index)``, ``name`` one of P, q, A, b, lb,
    ub and ``index`` the entries of that array (None: all of them).  Taking
    ``inst.qp_data()`` at these positions builds a solver's right-hand side in
    one call per tick.
    """
    layout = qp_data_layout(inst.P.shape[0], inst.A.shape[0])
    positions = []
    for name, index in parts:
        start, size = layout[name]
        positions.append(start + (np.arange(size) if index is None else np.asarray(index)))
    return np.concatenate(positions)


def finite_bounds(inst: "Instance") -> tuple[np.ndarray, np.ndarray]:
    """Indices of the finite lower and upper bounds of ``x``."""
    return np.flatnonzero(np.isfinite(inst.lb)), np.flatnonzero(np.isfinite(inst.ub))


def project_to_trocar(problem: "Problem", q: np.ndarray, tol: float = 1e-13, max_iter: int = 30) -> np.ndarray:
    """Joint angles near ``q`` with E_rcm(q) = 0 (2): Gauss-Newton with minimum-norm steps.

    Raises ``RuntimeError`` if ``|E_rcm|`` does not fall below ``tol`` (m).
    """
    for _ in range(max_iter):
        kin = problem.kinematics(q, problem.rcm)
        if np.linalg.norm(kin["E_rcm"]) < tol:
            return q
        q = q - np.linalg.lstsq(kin["J_rcm"], kin["E_rcm"], rcond=1e-10)[0]
    raise RuntimeError(f"could not bring q = {q} onto the trocar (|E_rcm| = {np.linalg.norm(kin['E_rcm']):.2e} m)")


def trocar_rollout(problem: "Problem", ticks: int, period: float) -> list[tuple[np.ndarray, float]]:
    """States ``(q, t)`` of a kinematic run of the scenario from q0, ``period`` seconds apart.

    qdot is the solution of the KKT system (25) of the ``condensed`` form
    (clipped to the box); after each step q is brought back on the trocar,
    so that every state has |E_rcm| < 1e-13 m.
    """
    condensed = problem.with_formulation("condensed")
    q, states = problem.q0.copy(), []
    for k in range(ticks):
        t = k * period
        states.append((q, t))
        inst = condensed.instance(q, t)
        qdot = np.clip(np.linalg.solve(inst.W, inst.l)[: len(q)], inst.lb, inst.ub)
        q = project_to_trocar(problem, q + period * qdot)
    return states


def trocar_states(
    problem: "Problem", count: int, seed: int, spread: float = 0.03, period: float = 0.05
) -> list[tuple[np.ndarray, float]]:
    """``count`` seeded states ``(q, t)`` on the trocar along the scenario.

    Each is a state of :func:`trocar_rollout` (the whole scenario at
    ``period``) picked at random, perturbed by a normal of ``spread`` rad
    and brought back on the trocar (|E_rcm| < 1e-13 m).
    """
    rollout = trocar_rollout(problem, int(round(problem.duration / period)), period)
    rng = np.random.default_rng(seed)
    states = []
    for k in rng.integers(len(rollout), size=count):
        q, t = rollout[k]
        q = np.clip(q + spread * rng.standard_normal(len(q)), problem.q_min, problem.q_max)
        states.append((project_to_trocar(problem, q), t))
    return states
