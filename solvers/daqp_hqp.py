"""``daqp-hqp``: the strict hierarchy RCM > tip > manipulability in one DAQP call.

The levels of :mod:`qpbench.backends.lexicographic`'s cascade (``lex:NAME``: three
QPs a tick) as one hierarchical QP (:mod:`qpbench.backends.hierarchy`), solved by
``daqp.solve(H, f, A, bupper, blower, sense, break_points)``: the joint box
hard, then the RCM rows, then the tip rows, each level's violation minimized
in turn, and the manipulability objective with what freedom is left.  The
tasks are read from an instance of any formulation, as the cascade reads
them; on the ``hierarchy`` formulation its own rows are used as they are.

Where both tasks are feasible its command is the cascade's (and
``condensed``'s); elsewhere it is the cascade's up to DAQP's tolerances
(``docs/backends.md``, "Strict priorities in one call"): the levels' slacks
are accepted below ``primal_tol`` and penalized with ``rho_soft`` until
DAQP's proximal iterations settle (:data:`qpbench.backends.hierarchy.DAQP_TUNED`
lowers ``rho_soft`` from 1e-6 to 1e-8: medians of 1e-8 to 2e-6 on the stress
scenarios), and
where a level's dual is degenerate DAQP may keep a box constraint that the
cascade releases, giving the same task residuals with a larger objective.

Each call is a cold solve (``daqp_quadprog``): DAQP's hierarchical solver
forms its working set level by level at every call, and a warm-started
persistent ``daqp.Model`` took the same iterations here (``docs/backends.md``).

Settings: ``acceleration_bounds`` (True), the cascade's rule
(:func:`qpbench.backends.lexicographic.task_box`); ``options`` (None), DAQP settings
(``daqp.Model().settings``) over ``DAQP_TUNED`` and the preset's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import daqp
import numpy as np

from qpbench.backends import hierarchy
from qpbench.backends.base import Backend, StepResult, failed
from qpbench.backends.daqp_flags import status_text
from qpbench.backends.lexicographic import task_box
from qpbench.common.timing import Timer
from qpbench.backends.presets import default_accuracy

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

    from qpbench.model.problem import Problem

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("daqp-hqp",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "lexicographic"
REQUIRES = ("daqp",)


class DaqpHqp(Backend):
    """RCM > tip > manipulability by DAQP's hierarchical QP, one ``daqp.solve`` per tick."""

    name = "daqp-hqp"
    kind = "lexicographic"
    #: Not a solver of (22): its answer is (22)'s only where both tasks are feasible
    #: (docs/backends.md).
    is_qp: ClassVar[bool] = False
    inequality_refusal: ClassVar[str] = "the hierarchy's levels are the equality tasks of (20)"
    #: Its rows are priority levels, met as closely as the levels above allow: a solved step
    #: claims the box alone.
    claims_equalities: ClassVar[bool] = False
    default_accuracy = default_accuracy("daqp")
    defaults: ClassVar[dict[str, Any]] = {"acceleration_bounds": True, "options": None}

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        self.options = hierarchy.daqp_options(self.name, preset, self.settings)

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Keep the problem (its weights h0, h1) and the objective matrix H of its hierarchy."""
        super().reset(problem, q)
        self._H = hierarchy.objective_matrix(problem.nq, problem.weights["h1"])

    def levels(self, inst: "Instance") -> tuple[np.ndarray, ...]:
        """``H, f, A, b, lo, hi`` of the hierarchy at ``inst``.

        Rows in the instance's order, tip first.
        """
        problem = self.problem
        if problem is None:
            raise RuntimeError(
                f"{self.name}: reset(problem, q) before step (the weights h0, h1 are the problem's)"
            )
        box = task_box(inst, problem, self.settings["acceleration_bounds"])
        nq = inst.nq
        lo, hi = (inst.lb[:nq], inst.ub[:nq]) if box is None else box
        if inst.formulation == "hierarchy":
            return inst.P, inst.q, inst.A, inst.b, lo, hi
        return (self._H, *hierarchy.task_data(inst, problem.weights["h0"]), lo, hi)

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """One hierarchical solve (:func:`qpbench.backends.hierarchy.step_result` classifies it)."""
        with Timer() as timer:
            H, f, A, b, lo, hi = self.levels(inst)
            data = hierarchy.daqp_data(H, f, A, b, lo, hi)
            if not (
                np.isfinite(data.A).all() and np.isfinite(data.bupper).all() and (lo <= hi).all()
            ):
                return failed(
                    f"{self.name}: the levels have non-finite rows or a crossed box", nq=inst.nq
                )
            sense = np.zeros(data.bupper.size, dtype=np.intc)
            x, _, flag, info = daqp.solve(
                data.H,
                data.f,
                data.A,
                data.bupper,
                data.blower,
                sense,
                data.break_points,
                **self.options,
            )
        extras = {"internal_us": 1e6 * (info["setup_time"] + info["solve_time"]), "setup": True}
        step = hierarchy.step_result(
            x, flag, status_text(flag), self.accuracy, timer.us, self.name, (A, b, lo, hi), extras
        )
        step.iterations = int(info["iterations"])
        return step


BACKENDS = {DaqpHqp.name: DaqpHqp}
