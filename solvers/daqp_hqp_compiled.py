"""``daqp-hqp-compiled``: the strict hierarchy RCM > tip > manipulability, the whole tick in C.

``daqp-hqp`` compiled (:mod:`qpbench.backends.compiled_tick`, template
``qpbench/c/qpbench_hierarchy.c``): one C call a tick evaluates the generated
QP function of the ``hierarchy`` formulation of the run's problem (the tasks
of (20), each level's rows of equal norm, the manipulability objective, the
joint box with the acceleration bounds; :mod:`qpbench.backends.hierarchy`), solves it
with one call of DAQP's hierarchical QP (the ``daqp`` package's DAQP, whose
C API ``qpbench/c/daqp_hqp_api.h`` declares) and applies the status rule of
:func:`qpbench.backends.hierarchy.step_result`.  Whatever the scenario's formulation,
the tick solves its ``hierarchy`` formulation, as ``daqp-hqp`` reads the
tasks of any formulation: the two give the same commands.

Without a C compiler, or with a ``daqp`` other than the release the tick
declares, it warns and runs ``daqp-hqp``'s Python path.  Settings:
``options`` (None), DAQP settings by name
(:data:`qpbench.backends.c_sources.HIERARCHY_SETTABLE`); ``acceleration_bounds``
(True), as for ``daqp-hqp``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from qpbench.backends import compiled_tick as ct
from qpbench.backends import c_sources
from qpbench.backends import hierarchy
from qpbench.backends.base import Status, StepResult, failed
from qpbench.backends.compiled import CompiledBackend
from qpbench.backends.daqp_flags import status_text
from qpbench.backends.solution import check_instance

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

    from qpbench.model.problem import Problem

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("daqp-hqp-compiled",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "compiled"
REQUIRES = ()

_STATUS = (Status.SOLVED, Status.INACCURATE, Status.FAILED)


class DaqpHqpCompiled(CompiledBackend):
    """RCM > tip > manipulability by the compiled tick.

    Generated levels, DAQP's hierarchical QP in C.
    """

    name = "daqp-hqp-compiled"
    #: Not a solver of (22): its answer is (22)'s only where both tasks are feasible
    #: (docs/backends.md).
    is_qp: ClassVar[bool] = False
    #: Its rows are priority levels, met as closely as the levels above allow: a solved step
    #: claims the box alone.
    claims_equalities: ClassVar[bool] = False
    flavour: ClassVar[c_sources.Flavour] = c_sources.HIERARCHY_TICK
    fallback: ClassVar[str] = "daqp-hqp"
    inequality_refusal: ClassVar[str] = "the hierarchy's levels are the equality tasks of (20)"
    defaults: ClassVar[dict[str, Any]] = {"options": None, "acceleration_bounds": True}
    tuned = hierarchy.DAQP_TUNED

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        hierarchy.daqp_options(self.name, preset, self.settings)  # checks them as daqp-hqp does

    def tick_problem(self, problem: "Problem") -> "Problem":
        """``problem``'s ``hierarchy`` formulation.

        See :func:`qpbench.backends.compiled_tick.hierarchy_problem`.
        """
        return ct.hierarchy_problem(problem, self.settings["acceleration_bounds"])

    def fallback_settings(self) -> dict[str, Any]:
        """``daqp-hqp``'s settings: the options and ``acceleration_bounds``."""
        return {
            **super().fallback_settings(),
            "acceleration_bounds": self.settings["acceleration_bounds"],
        }

    def _solved(self) -> tuple[StepResult, float]:
        """The StepResult of a solved tick, read from the controller's buffers, and mu.

        Read by C's rule.
        """
        tick = self._tick
        assert tick is not None  # called after a compiled tick
        info = tick.info()
        x = tick.x.copy()
        extras = {
            "setup": True,
            "internal_us": info.daqp_us,
            "model_us": info.model_us,
            "mu": info.mu,
            "exitflag": info.exitflag,
            "tip_residual": info.tip_residual,
            "rcm_residual": info.rcm_residual,
        }
        return StepResult(
            x,
            Status.SOLVED,
            info.solve_us,
            info.iterations,
            info.primal_residual,
            None,
            None,
            "",
            x.copy(),
            extras,
        ), info.mu

    def _classified(self, info: ct.TickInfo) -> StepResult:
        """A tick C did not solve, classified again.

        By :func:`qpbench.backends.hierarchy.step_result` (they must agree).
        """
        tick = self._tick
        assert tick is not None  # called after a compiled tick
        inst = tick.instance()
        if info.reason in ct.BEFORE_DAQP:
            reason = check_instance(inst) or f"data refused (reason {info.reason})"
            return failed(f"{self.name}: {reason}", nq=tick.nq)
        extras = {
            "setup": True,
            "internal_us": info.daqp_us,
            "model_us": info.model_us,
            "mu": info.mu,
        }
        x = None if info.reason in (ct.SOLVER_FAILED, ct.NO_SOLUTION) else tick.x.copy()
        step = hierarchy.step_result(
            x,
            info.exitflag,
            status_text(info.exitflag),
            self.accuracy,
            info.solve_us,
            self.name,
            (inst.A, inst.b, inst.lb, inst.ub),
            extras,
        )
        step.iterations = info.iterations
        if _STATUS.index(step.status) != info.status:  # the two status rules must agree
            raise RuntimeError(
                f"compiled status {info.status} but Python's rule says {step.status.value}"
            )
        return step

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """The compiled solve of an instance.

        Its ``hierarchy`` formulation's data at the same state.
        """
        if self._tick is None:
            assert self._fallback is not None  # reset() makes it wherever the tick is None
            return self._fallback.solve(inst, dt)
        if inst.formulation != "hierarchy" or inst.P.shape[0] != self._tick.n:
            assert self._target is not None  # the tick was built at reset()
            inst = self._target.instance(inst.q_state, inst.t, inst.qdot_prev)
        reason = check_instance(inst)
        if reason:
            return failed(f"{self.name}: {reason}")
        return self._compiled_solve(inst)


BACKENDS = {DaqpHqpCompiled.name: DaqpHqpCompiled}
