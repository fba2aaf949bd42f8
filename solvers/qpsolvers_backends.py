"""QP (22) through qpsolvers: ``qpsolvers:NAME`` for every solver qpsolvers finds.

One generic class, :class:`QpsolversBackend`, calls
``qpsolvers.solve_problem`` on the instance as given (dense P and A, the
box as ``lb <= x <= ub``) with a fresh solver each tick, the qpsolvers way.
Every backend is that class with another qpsolvers solver name: ``qpsolvers:NAME``
for every solver in ``qpsolvers.available_solvers`` (``osqp``, ``proxqp``,
``clarabel``, ``daqp``, ``piqp``, ``quadprog``, ...).  ``osqp``, ``proxsuite``
and ``clarabel`` are aliases of ``qpsolvers:osqp``, ``qpsolvers:proxqp`` and
``qpsolvers:clarabel`` (:data:`ALIASES`).

Settings
--------
``warm_start`` (False)
    pass the previous tick's x as qpsolvers ``initvals`` (solvers that
    ignore it, such as Clarabel, DAQP and quadprog, ignore it).
``options`` (None)
    a dict of solver keywords forwarded to ``solve_problem``; they override
    the preset's keywords (:data:`qpbench.backends.presets.TOLERANCES`), which
    override :data:`TUNED` (``qpsolvers:daqp``: ``eq_reduction`` 1).

Status, residuals and the presets follow :func:`step_result`.
"""

from __future__ import annotations

import warnings
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Mapping

import numpy as np
import qpsolvers

from qpbench.backends.base import Backend, StepResult, failed
from qpbench.backends.solution import (
    Residuals,
    SolverOutput,
    check_instance,
    qp_problem,
    step_result,
)
from qpbench.backends.daqp_flags import QP_TUNED
from qpbench.common.timing import Timer
from qpbench.backends.presets import default_accuracy, merged_options

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

    from qpbench.model.problem import Problem


#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("qpsolvers:*",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog): each
#: solver qpsolvers 4.13 knows, and the library its qpsolvers interface imports.
KIND = "qpsolvers"
REQUIRES = {
    "qpsolvers:clarabel": ("qpsolvers", "clarabel"),
    "qpsolvers:copt": ("qpsolvers", "coptpy"),
    "qpsolvers:cvxopt": ("qpsolvers", "cvxopt"),
    "qpsolvers:daqp": ("qpsolvers", "daqp"),
    "qpsolvers:ecos": ("qpsolvers", "ecos"),
    "qpsolvers:gurobi": ("qpsolvers", "gurobipy"),
    "qpsolvers:highs": ("qpsolvers", "highspy"),
    "qpsolvers:hpipm": ("qpsolvers", "hpipm_python"),
    "qpsolvers:jaxopt_osqp": ("qpsolvers", "jaxopt"),
    "qpsolvers:kvxopt": ("qpsolvers", "kvxopt"),
    "qpsolvers:mosek": ("qpsolvers", "mosek"),
    "qpsolvers:nppro": ("qpsolvers", "nppro"),
    "qpsolvers:osqp": ("qpsolvers", "osqp"),
    "qpsolvers:pdhcg": ("qpsolvers", "pdhcg"),
    "qpsolvers:piqp": ("qpsolvers", "piqp"),
    "qpsolvers:proxqp": ("qpsolvers", "proxsuite"),
    "qpsolvers:pyqpmad": ("qpsolvers", "pyqpmad"),
    "qpsolvers:qpalm": ("qpsolvers", "qpalm"),
    "qpsolvers:qpax": ("qpsolvers", "qpax"),
    "qpsolvers:qpoases": ("qpsolvers", "qpoases"),
    "qpsolvers:qpswift": ("qpsolvers", "qpSWIFT"),
    "qpsolvers:qtqp": ("qpsolvers", "qtqp"),
    "qpsolvers:quadprog": ("qpsolvers", "quadprog"),
    "qpsolvers:scs": ("qpsolvers", "scs"),
    "qpsolvers:sip": ("qpsolvers", "sip_qp_python"),
}
#: Solver keywords that differ from a solver's defaults here, under the preset's and the user's
#: (``merged_options``): DAQP's ``eq_reduction`` on, as for ``daqp-native``
#: (:data:`qpbench.backends.daqp_flags.QP_TUNED`; without it qpsolvers' call fails feasible
#: ``vfi`` ticks as primal infeasible).
TUNED: Mapping[str, Mapping[str, Any]] = MappingProxyType({"daqp": QP_TUNED})
#: Short names of three of them.
ALIASES = {
    "osqp": "qpsolvers:osqp",
    "proxsuite": "qpsolvers:proxqp",
    "clarabel": "qpsolvers:clarabel",
}


class QpsolversBackend(Backend):
    """Problem (22) solved by ``qpsolvers.solve_problem(problem, solver)``.

    One fresh solve per tick.
    """

    solver: ClassVar[str] = ""
    kind: ClassVar[str] = "qpsolvers"
    defaults: ClassVar[dict[str, Any]] = {"warm_start": False, "options": None}

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        tuned = TUNED.get(self.solver, MappingProxyType({}))
        self.options = merged_options(
            self.name, self.solver, preset, self.settings["options"], tuned
        )
        if self.settings["options"]:
            check_options(self.name, self.solver, self.options, sorted(self.settings["options"]))
        self._x: np.ndarray | None = None
        self._residuals = Residuals()

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Forget the previous solution (the warm start)."""
        super().reset(problem, q)
        self._x = None

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """One ``solve_problem`` call; only that call is timed."""
        reason = check_instance(inst)
        if reason:
            return failed(f"{self.name}: {reason}")
        problem = qp_problem(inst)
        warm = self._x if self.settings["warm_start"] else None
        if warm is not None and warm.shape != inst.q.shape:
            warm = None
        with warnings.catch_warnings():
            warnings.simplefilter(
                "ignore"
            )  # qpsolvers warns on every unsuccessful solve: the status says it
            with Timer() as timer:
                sol = qpsolvers.solve_problem(problem, self.solver, initvals=warm, **self.options)
        extras = sol.extras
        out = SolverOutput(
            sol.x, sol.y, sol.z_box, bool(sol.found), _status(extras), _iterations(extras)
        )
        result = step_result(
            inst, out, self.accuracy, timer.us, self.name, residuals=self._residuals
        )
        self._x = result.x if result.ok else None
        return result


def check_options(name: str, solver: str, options: dict[str, Any], given: list[str]) -> None:
    """Raise ``ValueError`` where ``solver`` refuses ``options`` (``given``: the user's names).

    One solve of a two-variable QP with them, before any run: a solver that
    raises on an unknown or mistyped option (all of qpsolvers' but PIQP, whose
    interface drops unknown names) fails here in one line instead of every tick.
    """
    probe = qpsolvers.Problem(
        np.eye(2), np.ones(2), np.array([[1.0, 0.0]]), np.ones(1), np.ones((1, 2)), np.ones(1)
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            qpsolvers.solve_problem(probe, solver, **options)
        except Exception as exc:  # each solver raises its own kind (TypeError, ValueError, ...)
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(
                f"backend {name!r}: option(s) {given} refused by {solver} (qpsolvers): {text}"
            ) from None


def _status(extras: dict[str, Any]) -> str:
    """The solver's own status word, wherever qpsolvers keeps it ("" if it keeps none)."""
    status = extras.get("status", getattr(extras.get("info"), "status", ""))
    return str(status)


def _iterations(extras: dict[str, Any]) -> int:
    """Iterations, wherever qpsolvers keeps them (0 if it keeps none)."""
    info = extras.get("info")
    count = extras.get("iterations", getattr(info, "iter", 0))
    return int(np.max(count)) if np.size(count) else 0  # quadprog gives [iterations, deletions]


def _backend_class(name: str, solver: str) -> type[QpsolversBackend]:
    """The backend class named ``name`` for qpsolvers solver ``solver`` (no code per solver)."""
    doc = f"Problem (22) through qpsolvers with solver {solver!r}, the box as given."
    attributes = {
        "name": name,
        "solver": solver,
        "default_accuracy": default_accuracy(solver),
        "__doc__": doc,
    }
    return type(f"Qpsolvers_{solver}", (QpsolversBackend,), attributes)


BACKENDS = {
    f"qpsolvers:{solver}": _backend_class(f"qpsolvers:{solver}", solver)
    for solver in qpsolvers.available_solvers
}
#: Why an alias's solver is missing here (qpbench.backends.registry reports it under the backend
#: name).
MISSING = {
    target: (
        f"qpsolvers finds no solver {target.partition(':')[2]!r} here (is its package installed?)"
    )
    for target in ALIASES.values()
    if target not in BACKENDS
}
