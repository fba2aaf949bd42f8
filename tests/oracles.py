"""Reference backends of the tests: exact solves through an independent path (qpsolvers)."""

from __future__ import annotations

import qpsolvers

from qpbench.backends.base import Backend, Status, StepResult, failed
from qpbench.common.timing import Timer


class ExactQP(Backend):
    """Reference backend of these tests: ProxQP through qpsolvers at 1e-9."""

    name = "test-proxqp"

    def solve(self, inst, dt):
        with Timer() as timer:
            x = qpsolvers.solve_qp(
                inst.P,
                inst.q,
                A=inst.A,
                b=inst.b,
                lb=inst.lb,
                ub=inst.ub,
                solver="proxqp",
                eps_abs=1e-9,
                eps_rel=0.0,
            )
        if x is None:
            return failed("proxqp found no solution", timer.us)
        return StepResult(qdot=x[:7], status=Status.SOLVED, solve_time_us=timer.us, x=x)
