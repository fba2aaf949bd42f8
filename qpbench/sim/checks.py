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
"""

from __future__ import annotations

import operator
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from qpbench.model.instance import Instance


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
