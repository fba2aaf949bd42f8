"""``proxsuite-native``: one persistent dense ProxQP solver with a native box, warm-started.

``proxsuite.proxqp.dense.QP(n, n_eq, 0, box_constraints=True)`` is created
at the first step after reset with ``init(H=P, g=q, A, b, l_box=lb,
u_box=ub)``; each later tick is ``update(...)`` then ``solve()`` with
``initial_guess = WARM_START_WITH_PREVIOUS_RESULT`` (the previous tick's x,
y, z).  The box is ProxQP's own (``box_constraints=True``), not rows of C.

Settings
--------
``warm_start`` (True)
    start each solve from the previous result; False: ProxQP's default
    equality-constrained initial guess.
``update_preconditioner`` (False)
    recompute the Ruiz equilibration at each update (False keeps the one of
    the first tick, ProxQP's default for ``update``).
``options`` (None)
    a dict of ``qp.settings`` attributes (``max_iter``, ``rho``, ...) that
    override the preset's and :data:`TUNED`.

One ProxQP default is changed (:data:`TUNED`): ``eps_primal_inf`` 1e-4 ->
1e-8.  At 1e-4 ProxQP's primal-infeasibility test fires at iteration 0 on
feasible ``paper`` instances with an active bound (multipliers of ~1e3 on a
rank-deficient A); at 1e-8 it still reports every infeasible instance of the
test suite (docs/backends.md).
"""

from __future__ import annotations

from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Mapping

from proxsuite import proxqp

from qpbench.backends.persistent import PersistentBackend
from qpbench.backends.solution import SolverOutput
from qpbench.backends.presets import default_accuracy

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("proxsuite-native",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "native"
REQUIRES = ("proxsuite",)


#: ProxQP settings that differ from ProxQP's defaults here (see the module docstring).
TUNED: Mapping[str, Any] = MappingProxyType({"eps_primal_inf": 1e-8})


class ProxsuiteNative(PersistentBackend):
    """Problem (22) by a persistent ``proxqp.dense.QP`` (proximal augmented Lagrangian)."""

    name = "proxsuite-native"
    solver = "proxqp"
    default_accuracy = default_accuracy("proxqp")

    @classmethod
    def solver_settings(cls) -> Any:
        """ProxQP's ``qp.settings`` (a ``proxqp.Settings``)."""
        return proxqp.dense.QP(1, 0, 0).settings

    def effective_settings(self) -> dict[str, Any]:
        """The base's, with :data:`TUNED` under the preset's and the given options."""
        return {**super().effective_settings(), "options": {**TUNED, **self.options}}

    defaults: ClassVar[dict[str, Any]] = {
        **PersistentBackend.defaults,
        "warm_start": True,
        "update_preconditioner": False,
    }

    def _setup(self, inst: "Instance") -> None:
        n, m = inst.P.shape[0], inst.A.shape[0]
        self._qp = proxqp.dense.QP(n, m, 0, box_constraints=True)
        self._qp.settings.verbose = False
        self._qp.settings.compute_timings = (
            True  # ProxQP's own clock, for the internal time of `qpbench perf`
        )
        for key, value in {**TUNED, **self.options}.items():
            setattr(self._qp.settings, key, value)
        self._qp.init(
            H=inst.P,
            g=inst.q,
            A=inst.A,
            b=inst.b,
            C=None,
            l=None,
            u=None,
            l_box=inst.lb,
            u_box=inst.ub,
        )

    def _update(self, inst: "Instance") -> bool:
        if self.settings["warm_start"]:  # the first solve after setup keeps ProxQP's default guess
            self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._qp.update(
            H=inst.P,
            g=inst.q,
            A=inst.A,
            b=inst.b,
            l_box=inst.lb,
            u_box=inst.ub,
            update_preconditioner=self.settings["update_preconditioner"],
        )
        return False

    def _solve(self) -> SolverOutput:
        self._qp.solve()
        r = self._qp.results
        found = r.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
        # views of ProxQP's results, valid until the next solve: step_result copies what it keeps
        return SolverOutput(
            r.x, r.y, r.z, found, str(r.info.status), int(r.info.iter), r.info.run_time
        )


BACKENDS = {ProxsuiteNative.name: ProxsuiteNative}
