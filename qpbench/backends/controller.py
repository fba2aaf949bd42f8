"""``qpbench.controller(problem)``: the controller of (22) as one object.

Called once per control tick.

::

    ctrl = qpbench.controller(problem, solver="daqp")
    for k in range(n):
        s = ctrl(q, k * problem.dt)          # or ctrl(q, t, qdot_prev=last_command)
        command = s.qdot                      # zeros when s.status is failed (hold)

Each call is one compiled tick (:mod:`qpbench.backends.compiled_tick`): the generated
QP of (20)-(22) at (q, t), DAQP warm-started in C from the last tick's
working set, qpsolvers' residuals and qpbench's status rule.  The call
returns the :class:`~qpbench.backends.base.StepResult` (qdot, status, residuals,
iterations, ``info["mu"]``); :attr:`Controller.mu` is the last tick's
manipulability.  ``qpbench export-controller`` writes the same tick as C
sources for a loop without Python (``docs/deploy.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np

from qpbench.backends.base import StepResult
from qpbench.backends.registry import backend as make_backend

if TYPE_CHECKING:
    from qpbench.backends.compiled import CompiledBackend
    from qpbench.model.problem import Problem

#: Solvers with a compiled tick, and the backend that runs it (``daqp-hqp``: the strict hierarchy).
COMPILED = {"daqp": "daqp-compiled", "daqp-hqp": "daqp-hqp-compiled"}


class Controller:
    """The compiled tick of one problem; :meth:`__call__` once per control period.

    Parameters
    ----------
    problem
        The loaded problem (scenario, formulation).
    solver
        ``"daqp"`` (the QP of the problem's formulation) or ``"daqp-hqp"`` (the
        strict hierarchy RCM > tip > manipulability), :data:`COMPILED`.
    preset, options
        As for the ``daqp-compiled`` backend (``docs/backends.md``).
    """

    def __init__(
        self,
        problem: "Problem",
        solver: str = "daqp",
        preset: str = "default",
        options: dict[str, Any] | None = None,
    ) -> None:
        if solver not in COMPILED:
            raise ValueError(
                f"no compiled tick for solver {solver!r}; available: {', '.join(COMPILED)}"
            )
        self.problem = problem
        # COMPILED names compiled backends only
        self.backend = cast(
            "CompiledBackend", make_backend(COMPILED[solver], preset=preset, options=options)
        )
        self.backend.reset(problem, problem.q0.copy())
        self.mu: float | None = None
        self._command = np.zeros(problem.nq)

    @property
    def compiled(self) -> bool:
        """Whether the ticks run in C (False: no C compiler, the Python fallback)."""
        return self.backend.compiled

    def __call__(self, q: np.ndarray, t: float, qdot_prev: np.ndarray | None = None) -> StepResult:
        """One tick at joint angles ``q`` (rad) and time ``t`` (s).

        ``qdot_prev`` is the command applied last period (None: this
        controller's own last output).  Never raises for a failed tick: its
        status is failed and qdot zeros.
        """
        previous = self._command if qdot_prev is None else qdot_prev
        step, self.mu = self.backend.tick(self.problem, q, t, self.problem.dt, previous)
        step.info["mu"] = self.mu
        self._command = step.qdot  # zeros after a failed tick: the hold
        return step

    def reset(self) -> None:
        """Drop the warm start and the previous command."""
        self.backend.reset(self.problem, self.problem.q0.copy())
        self._command = np.zeros(self.problem.nq)


def controller(
    problem: "Problem",
    solver: str = "daqp",
    preset: str = "default",
    options: dict[str, Any] | None = None,
) -> Controller:
    """A :class:`Controller` of ``problem`` (its compiled tick, built and cached on first use)."""
    return Controller(problem, solver, preset, options)
