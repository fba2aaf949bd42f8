"""Independent checks of every step: the returned x against the instance's own constraints.

A step is accepted on the solver's word (its status); DAQP's issue #82 ("returns infeasible
solution but exitflag is feasible") is why a benchmark should not stop there.  After each
tick the harness recomputes, in numpy and with none of the backend's code, qpsolvers'
primal residual (``qpsolvers.Solution.primal_residual``) of the step's x against the
instance the backend solved (``Backend.last_instance``)::

    r_p = max(|A x - b|_inf, max_i(lb_i - x_i), max_i(x_i - ub_i), 0)

(Problem (22) has no inequality rows besides the box: ``Instance`` is ``A x = b,
lb <= x <= ub``.)  ``x`` is ``StepResult.x`` (qdot and psi, or the slack of ``soft``) where
the backend returns it, else qdot alone: then the box of qdot and the rows of ``A`` that
involve only qdot.  A backend whose rows are tasks rather than constraints
(``Backend.claims_equalities`` False: a strict hierarchy, the null-space baseline) is
checked against the box alone.  :func:`metrics` of :mod:`qpbench.sim.metrics` then counts
the steps reported *solved* whose residual exceeds the backend's own stated tolerance
(``Backend.accuracy``: the preset's, or the solver's default accuracy) as
``unverified_steps`` (``docs/harness.md``).

In the loop a :class:`StepChecker` only copies the instance's data and x into a
preallocated batch (two slice assignments a tick) and computes the residuals of a
batch at once (:func:`batch_residuals`): per tick, a tenth of what :func:`primal_residual`
costs in numpy calls.
"""

from __future__ import annotations

import math
import operator
from typing import TYPE_CHECKING, Any

import numpy as np

from qpbench.model.instance import qp_data_layout

if TYPE_CHECKING:
    from qpbench.backends.base import StepResult
    from qpbench.model.instance import Instance

#: Ticks a :class:`StepChecker` holds before it computes their residuals.
BATCH_TICKS = 256


def primal_residual(
    inst: "Instance", qdot: np.ndarray, x: np.ndarray | None, equalities: bool = True
) -> float:
    """qpsolvers' primal residual of a step against ``inst``'s constraints (module docstring).

    Parameters
    ----------
    inst
        The instance the backend solved: ``A``, ``b``, ``lb``, ``ub`` are read.
    qdot
        The step's command (nq).
    x
        The step's full primal vector (n), or None: qdot alone is then checked, against
        the box of qdot and the rows of ``A`` that are zero beyond qdot.
    equalities
        Check ``A x = b`` as well as the box (``Backend.claims_equalities``).

    Returns
    -------
    float
        ``max(|A x - b|_inf, max(lb - x), max(x - ub), 0)``; the box and the rows that
        can be checked where x is partial.
    """
    lb, ub = inst.lb, inst.ub
    if x is None or x.shape != lb.shape:
        return _partial_residual(inst, qdot, equalities)
    values = x.tolist()  # Python floats: one conversion instead of four numpy reductions
    box = max(
        max(map(operator.sub, lb.tolist(), values)), max(map(operator.sub, values, ub.tolist()))
    )
    if not equalities or not inst.b.size:
        return max(box, 0.0)
    rows = inst.A @ x
    rows -= inst.b
    return max(box, max(map(abs, rows.tolist())), 0.0)


def _partial_residual(inst: "Instance", qdot: np.ndarray, equalities: bool) -> float:
    """:func:`primal_residual` of qdot alone: its box and the rows of ``A`` zero beyond qdot."""
    nq = qdot.size
    box = max(float(np.max(inst.lb[:nq] - qdot)), float(np.max(qdot - inst.ub[:nq])), 0.0)
    if not equalities or not inst.b.size:
        return box
    A = inst.A
    own = ~np.any(A[:, nq:], axis=1) if A.shape[1] > nq else np.ones(A.shape[0], bool)
    if not own.any():
        return box
    return max(box, float(np.max(np.abs(A[own, :nq] @ qdot - inst.b[own]))))


def batch_residuals(data: np.ndarray, x: np.ndarray, m: int, equalities: bool) -> np.ndarray:
    """:func:`primal_residual` of ``k`` steps at once, from their instances' data.

    Parameters
    ----------
    data
        ``k`` rows of :meth:`~qpbench.model.instance.Instance.qp_data`
        (``[vec(P); q; vec(A); b; lb; ub]``, matrices column-major), all of one shape.
    x
        The ``k`` steps' primal vectors (k x n).
    m
        Equality rows of the instances.
    equalities
        Check ``A x = b`` as well as the box.
    """
    k, n = x.shape
    spans = {name: slice(a, a + size) for name, (a, size) in qp_data_layout(n, m).items()}
    lb, ub = data[:, spans["lb"]], data[:, spans["ub"]]
    worst = np.maximum(lb - x, x - ub).max(axis=1)
    if equalities and m:
        A_T = data[:, spans["A"]].reshape(k, n, m)  # vec(A) column-major: A transposed per row
        rows = np.einsum("kji,kj->ki", A_T, x) - data[:, spans["b"]]
        worst = np.maximum(worst, np.abs(rows).max(axis=1))
    return np.maximum(worst, 0.0)


class StepChecker:
    """The residuals of a run's applied steps into ``out`` (one entry per tick), in batches.

    :meth:`add` copies a step's instance data and x (the compiled tick's buffers are
    overwritten by its next tick) into a batch of :data:`BATCH_TICKS`; :meth:`flush` (called
    when the batch is full, when the instances change shape, and by the harness after the
    loop) computes them (:func:`batch_residuals`).  A step without a full x is checked at
    once by :func:`primal_residual`.  Neither raises: a step that cannot be checked keeps
    NaN (``unchecked_steps``).
    """

    def __init__(self, out: np.ndarray, equalities: bool = True, batch: int = BATCH_TICKS) -> None:
        self.out, self.equalities, self.batch = out, equalities, batch
        self._shape: tuple[int, int] | None = None
        self._data = self._x = np.zeros((0, 0))
        self._ticks: list[int] = []

    def add(self, k: int, inst: "Instance | None", step: "StepResult") -> None:
        """Record tick ``k``'s step against ``inst`` (None: nothing to check against)."""
        if inst is None:
            return
        try:
            self._add(k, inst, step)
        except Exception:  # noqa: BLE001 - a check that cannot be made is counted unchecked
            self.out[k] = math.nan

    def _add(self, k: int, inst: "Instance", step: "StepResult") -> None:
        x = step.x
        lb = inst.lb
        if x is None or x.shape != lb.shape:
            self.out[k] = primal_residual(inst, step.qdot, None, self.equalities)
            return
        shape = (lb.size, inst.b.size)
        if shape != self._shape:
            self.flush()
            self._start(shape, inst.qp_data().size)
        row = len(self._ticks)
        self._data[row] = inst.qp_data()
        self._x[row] = x
        self._ticks.append(k)
        if row + 1 == self.batch:
            self.flush()

    def _start(self, shape: tuple[int, int], size: int) -> None:
        """Buffers for a batch of instances of ``shape`` (n, m) with ``size`` data entries."""
        self._shape = shape
        self._data, self._x = np.zeros((self.batch, size)), np.zeros((self.batch, shape[0]))

    def flush(self) -> None:
        """The residuals of the steps held, into ``out``."""
        count, ticks = len(self._ticks), self._ticks
        if not count or self._shape is None:
            return
        self._ticks = []
        try:
            values: Any = batch_residuals(
                self._data[:count], self._x[:count], self._shape[1], self.equalities
            )
        except Exception:  # noqa: BLE001 - left NaN: unchecked
            return
        self.out[ticks] = values
