"""DAQP backends: a failed warm tick is solved again cold; qpsolvers:daqp reduces its equalities."""

from __future__ import annotations

import qpbench
from qpbench.backends.base import Status
from qpbench.solvers.daqp_native import DaqpNative


class RefusingOnce(DaqpNative):
    """daqp-native whose first warm update is refused, as DAQP refuses a stale working set."""

    refused = False

    def _update(self, inst):  # noqa: ANN001, ANN202 - the base's signature
        if not self.refused:
            self.refused = True
            raise RuntimeError("daqp update failed: error: overdetermined initial active set")
        return super()._update(inst)


def test_daqp_native_retries_a_refused_warm_start_cold():
    problem = qpbench.load_problem("sinusoid", formulation="vfi")
    backend = RefusingOnce()
    backend.reset(problem, problem.q0)
    inst = problem.instance(problem.q0, 0.0)
    first, second = backend.step(inst, problem.dt), backend.step(inst, problem.dt)
    assert first.status is Status.SOLVED and first.info["setup"]
    assert second.status is Status.SOLVED, second.reason
    assert second.info["setup"] and second.info["retried"]
    third = backend.step(inst, problem.dt)
    assert third.status is Status.SOLVED and not third.info["setup"]


def test_qpsolvers_daqp_reduces_the_equalities_as_daqp_native():
    """qpsolvers' daqp.solve call (equality rows with lower bound -1e30) and DAQP's automatic
    eq_reduction: "primal infeasible" on feasible vfi ticks of fast from t = 0.010 s."""
    assert qpbench.backend("qpsolvers:daqp").options["eq_reduction"] == 1
    assert (
        qpbench.backend("qpsolvers:daqp", options={"eq_reduction": 0}).options["eq_reduction"] == 0
    )
    problem = qpbench.load_problem("fast", formulation="vfi")
    result = qpbench.run(problem, "qpsolvers:daqp", duration=0.03)
    assert result.summary["failures"] == 0, result.failures
