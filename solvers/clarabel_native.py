"""``clarabel-native``: one persistent Clarabel solver whose data are updated in place.

Clarabel (interior point) has **no warm start**: every solve starts from
its own initial point, so the gain over ``clarabel`` is only the skipped
setup (equilibration, symbolic factorization, allocations).  The solver
is created at the first step after reset with the cones
``ZeroCone(m)`` for ``A x = b`` and ``NonnegativeCone`` for the finite
bounds as rows ``x_i <= ub_i`` and ``-x_i <= -lb_i``; P (upper triangle)
and the constraint matrix keep a fixed pattern, every entry that is not a
structural zero of the problem (:meth:`~qpbench.model.instance.Instance.layout`), so each tick is
``DefaultSolver.update(P=..., q=..., A=..., b=...)`` then ``solve()``.
In-place updates need ``presolve_enable = False`` (set here) and
``is_data_update_allowed()``; where Clarabel refuses them the solver is
rebuilt each tick.

Settings
--------
``update_in_place`` (True)
    update the data of the persistent solver; False rebuilds it each tick
    (and leaves Clarabel's presolve on).
``options`` (None)
    a dict of ``clarabel.DefaultSettings`` attributes overriding the preset's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, ClassVar

import clarabel
import numpy as np

from qpbench.backends.persistent import PersistentBackend
from qpbench.backends.solution import SolverOutput
from qpbench.backends.sparsity import CscPattern, RowStack, finite_bounds, gather
from qpbench.backends.presets import default_accuracy

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("clarabel-native",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "native"
REQUIRES = ("clarabel",)


def _guarded(call: Callable[[], Any], what: str) -> Any:
    """Run a Clarabel call, turning a Rust panic (a BaseException) into a RuntimeError."""
    try:
        return call()
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:  # pyo3's PanicException derives from BaseException
        raise RuntimeError(f"Clarabel {what} failed: {exc}") from exc


class ClarabelNative(PersistentBackend):
    """Problem (22) by a persistent ``clarabel.DefaultSolver`` (interior point, no warm start)."""

    name = "clarabel-native"
    solver = "clarabel"
    default_accuracy = default_accuracy("clarabel")

    @classmethod
    def solver_settings(cls) -> Any:
        """``clarabel.DefaultSettings()``."""
        return clarabel.DefaultSettings()

    defaults: ClassVar[dict[str, Any]] = {**PersistentBackend.defaults, "update_in_place": True}

    def _setup(self, inst: "Instance") -> None:
        layout, m = inst.layout(), inst.A.shape[0]
        self._lower, self._upper = finite_bounds(inst)
        index = np.concatenate([self._upper, self._lower])
        sign = np.concatenate([np.ones(len(self._upper)), -np.ones(len(self._lower))])
        self._P = CscPattern.upper(layout.P_mask())
        self._rows = RowStack(layout.A_mask(), index, sign)
        self._rhs_at = gather(inst, [("b", None), ("ub", self._upper), ("lb", self._lower)])
        self._rhs_sign = np.concatenate([np.ones(m), sign])
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = not self.settings["update_in_place"]
        settings.input_sparse_dropzeros = False
        for key, value in self.options.items():
            setattr(settings, key, value)
        cones = [clarabel.ZeroConeT(m), clarabel.NonnegativeConeT(len(index))]
        self._solver = _guarded(
            lambda: clarabel.DefaultSolver(
                self._P.matrix(inst.P),
                inst.q,
                self._rows.matrix(inst.A),
                self._rhs(inst),
                cones,
                settings,
            ),
            "setup",
        )
        self._in_place = self.settings["update_in_place"] and self._solver.is_data_update_allowed()

    def _rhs(self, inst: "Instance") -> np.ndarray:
        """``[b; ub_U; -lb_L]``, the right-hand side of the cones."""
        return inst.qp_data().take(self._rhs_at) * self._rhs_sign

    def _update(self, inst: "Instance") -> bool:
        if not self._in_place:
            self._setup(inst)
            return True
        P, A, b = self._P.values(inst.P), self._rows.values(inst.A), self._rhs(inst)
        _guarded(lambda: self._solver.update(P=P, q=inst.q, A=A, b=b), "update")
        return False

    def _solve(self) -> SolverOutput:
        res = _guarded(self._solver.solve, "solve")
        m = self._rows.m
        z = np.array(res.z)
        found = res.status == clarabel.SolverStatus.Solved
        # Clarabel's own res.solve_time is not used: it exceeds the wall time of update + solve
        # here.
        z_box = self._rows.box_duals(z[m:])
        return SolverOutput(
            np.array(res.x), z[:m], z_box, found, str(res.status), int(res.iterations)
        )


BACKENDS = {ClarabelNative.name: ClarabelNative}
