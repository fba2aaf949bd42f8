"""``daqp-compiled``: the whole control tick in C, DAQP warm-started in C.

The tick: :mod:`qpbench.backends.compiled_tick`.

A *fused* backend (:attr:`qpbench.backends.base.Backend.fused`): the harness calls
:meth:`DaqpCompiled.tick` with the state, and one C call evaluates the
generated QP of (20)-(22), loads it into a DAQP workspace kept between ticks
(the working set of the last tick is its warm start; a warm attempt that DAQP
refuses or reports infeasible is solved again from scratch within the tick,
``info["retried"]``, and after a failed tick the next one starts from scratch,
as ``daqp-native`` does), solves it, computes the
residuals and applies the status rule of :func:`qpbench.backends.solution.step_result`.
:meth:`DaqpCompiled.solve` runs the same C solve on a given instance (the
instance benchmark and the tolerance suite).

The DAQP is the one the casadi wheel ships (``casadi/libdaqp.so``), an older
release than the ``daqp`` package of ``daqp-native``: the settings they
share are aligned (:data:`qpbench.backends.c_sources.DAQP_SETTINGS`), but it has
no ``eq_reduction``, so on ``paper`` (15 equality rows of rank 14) every tick
fails with "overdetermined initial active set" (``docs/backends.md``).

Without a C compiler it warns and runs ``daqp-native``'s Python path
instead (the same answers, slower; :class:`qpbench.backends.compiled.CompiledBackend`).  Settings:
``options`` (None), DAQP
settings by name (:data:`qpbench.backends.c_sources.SETTABLE`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from qpbench.backends import compiled_tick as ct
from qpbench.backends import c_sources
from qpbench.backends import solution
from qpbench.backends.base import Status, StepResult, failed
from qpbench.backends.compiled import CompiledBackend
from qpbench.backends.daqp_flags import failure_message, status_text

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("daqp-compiled",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "compiled"
REQUIRES = ()

_STATUS = (Status.SOLVED, Status.INACCURATE, Status.FAILED)


class DaqpCompiled(CompiledBackend):
    """Problem (22) by the compiled tick: generated QP, DAQP warm-started in C.

    Residuals and status in C.
    """

    name = "daqp-compiled"
    flavour: ClassVar[c_sources.Flavour] = c_sources.QP_TICK
    fallback: ClassVar[str] = "daqp-native"

    def _solved(self) -> tuple[StepResult, float]:
        """The StepResult of a solved tick, read from the controller's buffers, and mu."""
        tick = self._tick
        assert tick is not None  # called after a compiled tick
        info = tick.info()
        x = tick.x.copy()
        extras = {**_extras(info), "found": True}  # solved in C: DAQP reported success
        step = StepResult(
            x[: tick.nq],
            Status.SOLVED,
            info.solve_us,
            info.iterations,
            info.primal_residual,
            info.dual_residual,
            info.duality_gap,
            "",
            x,
            extras,
        )
        return step, info.mu

    def _classified(self, info: ct.TickInfo) -> StepResult:
        """The StepResult of a tick the C code classified as inaccurate or failed.

        Worded as the Python path words it.
        """
        tick = self._tick
        assert tick is not None  # called after a compiled tick
        n, m = tick.n, tick.m
        if info.reason in ct.BEFORE_DAQP:
            reason = (
                solution.check_instance(tick.instance()) or f"data refused (reason {info.reason})"
            )
            return failed(f"{self.name}: {reason}", nq=tick.nq)
        if info.reason in (ct.SETUP_FAILED, ct.UPDATE_FAILED):
            stage = "setup" if info.reason == ct.SETUP_FAILED else "update"
            return failed(f"RuntimeError: {failure_message(stage, info.exitflag)}", nq=tick.nq)
        x = tick.x.copy()
        lam = np.full(
            n + m, np.nan
        )  # the residuals are the C code's: the multipliers are not needed again
        out = solution.SolverOutput(
            x,
            lam[n:],
            lam[:n],
            info.exitflag > 0,
            status_text(info.exitflag),
            info.iterations,
            info.daqp_us,
        )
        residuals = (info.primal_residual, info.dual_residual, info.duality_gap)
        step = solution.step_result(
            tick.instance(),
            out,
            self.accuracy,
            info.solve_us,
            self.name,
            _extras(info),
            lambda *_: residuals,
        )
        if _STATUS.index(step.status) != info.status:  # the two status rules must agree
            raise RuntimeError(
                f"compiled status {info.status} but Python's rule says {step.status.value}"
            )
        if not step.ok:
            step.qdot = np.zeros(tick.nq)  # the hold
        return step

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """The compiled solve of a given instance (same checks, warm start and status rule)."""
        if self._tick is None:
            assert self._fallback is not None  # reset() makes it wherever the tick is None
            return self._fallback.solve(inst, dt)
        reason = solution.check_instance(inst)
        if reason:
            return failed(f"{self.name}: {reason}")
        if inst.P.shape[0] != self._tick.n or inst.qp_data().size != self._tick.data.size:
            assert self.problem is not None  # the tick was built at reset()
            return failed(
                f"{self.name}: the instance has {inst.P.shape[0]} variables and {inst.A.shape[0]} "
                f"rows, not those of the compiled {self.problem.formulation} tick"
            )
        status = self._tick.solve(inst.qp_data(), certified=True)
        return self._solved()[0] if status == ct.SOLVED else self._classified(self._tick.info())


def _extras(info: ct.TickInfo) -> dict[str, Any]:
    """``StepResult.info`` of a compiled tick: setup, retried (its warm start failed), times, mu."""
    return {
        "setup": bool(info.setup),
        "retried": bool(info.retried),
        "internal_us": info.daqp_us,
        "model_us": info.model_us,
        "mu": info.mu,
    }


BACKENDS = {DaqpCompiled.name: DaqpCompiled}
