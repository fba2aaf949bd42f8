"""``daqp-native``: one persistent DAQP workspace (dual active set).

Warm-started with the last active set.

``daqp.Model`` keeps a DAQP workspace: ``setup(H, f, A, bupper, blower,
sense)`` at the first step after reset allocates it, and each later tick is
``update(H=P, f=q, A=A, bupper=..., blower=...)`` then ``solve()``.  An
update without ``sense`` keeps the previous solve's active set, so DAQP
starts from the last tick's working set (its warm start) and typically
needs one or two iterations.

DAQP's constraints are ``blower <= [x; A x] <= bupper``: the first n
entries are simple bounds on x (infinite for ``psi``), then the rows of
``A`` with ``sense = 5`` (equality), so ``bupper = [ub; b]`` and
``blower = [lb; b]``.  DAQP reads row-major arrays: P, symmetric, is passed
as its transpose (the same values, C-ordered), A as a C-ordered copy.  The multipliers
``info["lam"]`` follow qpsolvers' sign convention: ``z_box = lam[:n]``,
``y = lam[n:]``.  DAQP needs P positive definite, which (22) is with h1 > 0
(``qpbench show``).

One DAQP default is changed (:data:`TUNED`): ``eq_reduction`` 0 (automatic)
-> 1 (on).  DAQP reduces linearly dependent equalities automatically only in
solves that start from scratch; a warm-started update keeps the previous
working set unreduced, and on ``paper`` (15 equality rows of rank 14) the
update fails with "overdetermined initial active set" from the first ticks of
a closed loop on.  Forced on, every tick is reduced, as ``daqp.solve`` (and
so ``qpsolvers:daqp``) does on its cold solves.

A warm tick that fails (DAQP refuses the last working set, or reports the QP
infeasible from it) is solved again from a new workspace within the tick
(:attr:`~qpbench.backends.persistent.PersistentBackend.cold_retry`,
``info["retried"]``), as the compiled tick does in C: only a QP that fails
from scratch holds the robot.

Settings: ``options`` (None), a dict of DAQP settings (``iter_limit``,
``primal_tol``, ``dual_tol``, ...) that override the preset's and :data:`TUNED`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping

import daqp
import numpy as np

from qpbench.backends.daqp_flags import EQUALITY, QP_TUNED, failure_message, status_text
from qpbench.backends.persistent import PersistentBackend
from qpbench.backends.solution import SolverOutput
from qpbench.backends.sparsity import gather
from qpbench.backends.presets import default_accuracy

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("daqp-native",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "native"
REQUIRES = ("daqp",)

#: DAQP settings that differ from DAQP's defaults here (see the module docstring).
TUNED: Mapping[str, Any] = QP_TUNED


class DaqpNative(PersistentBackend):
    """Problem (22) by a persistent ``daqp.Model`` (dual active set, warm-started)."""

    name = "daqp-native"
    solver = "daqp"
    default_accuracy = default_accuracy("daqp")
    cold_retry = True

    @classmethod
    def solver_settings(cls) -> Any:
        """DAQP's settings dict with its defaults (``daqp.Model().settings``).

        DAQP ignores unknown keys silently.
        """
        return daqp.Model().settings

    def effective_settings(self) -> dict[str, Any]:
        """The base's, with :data:`TUNED` under the preset's and the given options."""
        return {**super().effective_settings(), "options": {**TUNED, **self.options}}

    def _setup(self, inst: "Instance") -> None:
        n, m = inst.P.shape[0], inst.A.shape[0]
        self._upper_at = gather(inst, [("ub", None), ("b", None)])
        self._lower_at = gather(inst, [("lb", None), ("b", None)])
        sense = np.zeros(n + m, dtype=np.intc)
        sense[n:] = EQUALITY
        self._model = daqp.Model()
        self._model.settings = {**TUNED, **self.options}
        flag = self._model.setup(*self._data(inst), sense)[0]
        if flag < 0:
            raise RuntimeError(failure_message("setup", flag))

    def _data(self, inst: "Instance") -> tuple[np.ndarray, ...]:
        """``H, f, A, bupper = [ub; b], blower = [lb; b]`` in DAQP's form."""
        data = inst.qp_data()
        return (
            inst.P.T,
            inst.q,
            np.ascontiguousarray(inst.A),
            data.take(self._upper_at),
            data.take(self._lower_at),
        )

    def _update(self, inst: "Instance") -> bool:
        H, f, A, upper, lower = self._data(inst)
        flag = self._model.update(H=H, f=f, A=A, bupper=upper, blower=lower)
        if flag < 0:
            raise RuntimeError(failure_message("update", flag))
        return False

    def _solve(self) -> SolverOutput:
        x, _, flag, info = self._model.solve()
        lam, n = info["lam"], len(x)
        status = status_text(flag)
        internal_us = 1e6 * (info["setup_time"] + info["solve_time"])
        return SolverOutput(
            x, lam[n:], lam[:n], flag > 0, status, int(info["iterations"]), internal_us
        )


BACKENDS = {DaqpNative.name: DaqpNative}
