"""``osqp-native``: one persistent OSQP solver, updated in place and warm-started each tick.

OSQP takes ``l <= C x <= u``: here ``C = [A; S]`` with S the rows of the
identity for the variables with a finite bound, ``l = [b; lb_S]`` and
``u = [b; ub_S]``.  P (upper triangle) and C are stored with a fixed
pattern (:class:`CscPattern`): every entry that CasADi does not
know to be structurally zero (:meth:`~qpbench.model.instance.Instance.layout`;
91 of P's 136 upper entries and 56 of A's 224 on ``projected``), so each
tick is one ``update(Px=..., q=..., Ax=..., l=..., u=...)`` without a new
symbolic factorization, then ``solve()``.  OSQP's ``warm_starting`` (on by default)
starts each solve from the previous primal and dual solution.

Settings: ``options`` (None), a dict of OSQP settings (``max_iter``,
``polishing``, ``rho``, ...) that override the preset's ``eps_abs``/``eps_rel``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import osqp

from qpbench.backends.persistent import PersistentBackend
from qpbench.backends.solution import SolverOutput
from qpbench.backends.sparsity import CscPattern, RowStack, gather
from qpbench.backends.presets import default_accuracy

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("osqp-native",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "native"
REQUIRES = ("osqp",)


class OsqpNative(PersistentBackend):
    """Problem (22) by a persistent ``osqp.OSQP`` object (ADMM, warm-started)."""

    name = "osqp-native"
    solver = "osqp"
    default_accuracy = default_accuracy("osqp")

    @classmethod
    def solver_settings(cls) -> Any:
        """OSQP's settings (``OSQPSettings``).

        Every name ``OSQP.setup`` takes but the renamed ones.
        """
        return osqp.OSQP().ext.OSQPSettings()

    def _setup(self, inst: "Instance") -> None:
        layout = inst.layout()
        self._box = np.flatnonzero(np.isfinite(inst.lb) | np.isfinite(inst.ub))
        self._P = CscPattern.upper(layout.P_mask())
        self._C = RowStack(layout.A_mask(), self._box, np.ones(len(self._box)))
        self._l_at = gather(inst, [("b", None), ("lb", self._box)])
        self._u_at = gather(inst, [("b", None), ("ub", self._box)])
        self._osqp = osqp.OSQP()
        l, u = self._bounds(inst)
        self._osqp.setup(
            P=self._P.matrix(inst.P),
            q=inst.q,
            A=self._C.matrix(inst.A),
            l=l,
            u=u,
            verbose=False,
            **self.options,
        )

    def _bounds(self, inst: "Instance") -> tuple[np.ndarray, np.ndarray]:
        """``l = [b; lb_S]`` and ``u = [b; ub_S]``."""
        data = inst.qp_data()
        return data.take(self._l_at), data.take(self._u_at)

    def _update(self, inst: "Instance") -> bool:
        l, u = self._bounds(inst)
        self._osqp.update(Px=self._P.values(inst.P), q=inst.q, Ax=self._C.values(inst.A), l=l, u=u)
        return False

    def _solve(self) -> SolverOutput:
        res = self._osqp.solve(raise_error=False)
        m = self._C.m
        z_box = self._C.box_duals(res.y[m:])
        found = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        internal_us = 1e6 * (res.info.update_time + res.info.solve_time)
        return SolverOutput(
            res.x, res.y[:m], z_box, found, res.info.status, int(res.info.iter), internal_us
        )


BACKENDS = {OsqpNative.name: OsqpNative}
