"""The strict hierarchy RCM > tip > manipulability as one hierarchical QP (DAQP's ``break_points``).

:mod:`qpbench.backends.lexicographic` solves the hierarchy as a cascade of three QPs
(Kanoun, Lamiraux, Wieber, IEEE T-RO 2011; Escande, Mansard, Wieber, IJRR
2014).  DAQP solves it in one call (Arnström, Bemporad, Axehill; DAQP's
"hierarchical QP"): the constraints are split into levels at ``break_points``,
the first level is hard, and each later level's violation is minimized in
turn (in the least-squares sense) without increasing those above it; what
freedom is left minimizes ``1/2 x^T H x + f^T x``.  Here

- level 0 (hard): the joint box ``lo <= qdot <= hi`` (Omega, with the
  acceleration bounds of :func:`qpbench.model.bounds.acceleration_box`);
- level 1: the RCM rows ``N^T J_rcm qdot = N^T v_rcm`` of (20), projected
  normal to the shaft (2 rows of full rank);
- level 2: the tip rows ``J_T qdot = v_d`` of (20) (3 rows);
- objective: the h1 and h0 terms of (21) with psi eliminated as in the
  ``condensed`` form, (17): ``H = (h1 + eps) I``, ``f = -h0 grad_q log mu``.

**Row scaling.**  DAQP normalizes every constraint row before solving (in
the metric of H: the rows of ``A R^-1``, ``H = R^T R``), so a level's
violation is minimized as ``sum_i (w_i / |a_i|)^2``, the residual of each
row weighted by its own norm, where the cascade minimizes ``|w|^2``.  The
two differ wherever a level cannot be met (by up to 2e-2 rad/s on ``fast``).
A least-squares residual is invariant under an orthogonal change of the
level's rows, ``|U (T qdot - v)| = |T qdot - v|``, and some orthogonal U
gives rows of equal norm (Schur-Horn: the diagonal of ``U T T^T U^T`` can be
made constant); with ``H`` a multiple of I, DAQP's normalization then scales
every row of a level by the same factor, and its hierarchy minimizes the
cascade's ``|w|``.  :func:`qpbench.model.rows.equal_norm_rows` builds that U from
Givens rotations, in the CasADi graph (the ``hierarchy`` formulation, so the
compiled tick has it too) and, compiled, for the tasks of any other
formulation (:func:`levels_function`).

The formulation ``hierarchy`` holds these data as one QP in qpsolvers'
convention (``P = H``, ``q = f``, ``A = [J_T; N^T J_rcm]`` rotated,
``b = [v_d; N^T v_rcm]`` rotated, the box): a QP backend reads the rows as
equalities (then its answer is ``condensed``'s wherever both tasks are
feasible: the h2 and h3 terms of (21) are constant on its feasible set); a
hierarchical backend reads them as levels (:func:`daqp_data`).
"""

from __future__ import annotations

import math
from functools import lru_cache
from types import MappingProxyType
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

import casadi as ca
import daqp
import numpy as np

from qpbench.backends.base import Status, StepResult, failed
from qpbench.model.codegen import FlatEvaluator, compile_function
from qpbench.backends.persistent import check_options
from qpbench.model.qp import HIERARCHY_EPS, N_RCM, N_TIP
from qpbench.model.rows import hierarchy_rows
from qpbench.backends.presets import merged_options

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: Regularization added to h1 in H, so that H is positive definite where h1 = 0 (the graph's).
EPS = HIERARCHY_EPS
#: DAQP settings of the hierarchy backends that differ from DAQP's defaults: the levels' soft
#: penalty (rho_soft 1e-6 leaves a level's slack up to ~3e-6 rad/s from the cascade's; 1e-9 made
#: DAQP give up a level on 4 of 2500 ticks of ``fast``; 1e-8 did neither on the stress scenarios,
#: docs/backends.md).
DAQP_TUNED = MappingProxyType({"rho_soft": 1e-8})
#: DAQP's exit flags of a hierarchical solve that give a point (``docs/backends.md``).
OPTIMAL, SOFT_OPTIMAL, CONSTRAINED_POINT = 1, 2, 3


@lru_cache(maxsize=4)
def levels_function(nq: int) -> FlatEvaluator:
    """The hierarchy's ``f, A, b`` from an instance's kinematic fields, compiled for nq joints.

    One C call.

    ``(J, v_d, J_rcm, N, v_rcm, JdH, h0) -> f = -h0 (J◇h) vec((J J^T)^-1)`` ((17)-(18)),
    ``A, b`` (:func:`hierarchy_rows` of ``J, v_d`` and ``N^T J_rcm, N^T v_rcm``):
    the ``hierarchy`` formulation's graph on the tasks of any other formulation.
    """
    J, J_rcm, N = (
        ca.SX.sym("J", N_TIP, nq),
        ca.SX.sym("J_rcm", N_TIP, nq),
        ca.SX.sym("N", N_TIP, N_RCM),
    )
    v_d, v_rcm, JdH, h0 = (
        ca.SX.sym("v_d", N_TIP),
        ca.SX.sym("v_rcm", N_TIP),
        ca.SX.sym("JdH", nq, 9),
        ca.SX.sym("h0"),
    )
    A, b = hierarchy_rows(J, v_d, N.T @ J_rcm, N.T @ v_rcm)
    f = -h0 * JdH @ ca.vec(ca.inv(J @ J.T))
    names = ["J", "v_d", "J_rcm", "N", "v_rcm", "JdH", "h0"]
    function = ca.Function(
        f"hierarchy_levels_{nq}",
        [J, v_d, J_rcm, N, v_rcm, JdH, h0],
        [f, A, b],
        names,
        ["f", "A", "b"],
    )
    return compile_function(function)


def daqp_options(name: str, preset: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """The DAQP settings of a hierarchy backend, checked.

    ``DAQP_TUNED``, then the preset's, then ``options``.
    """
    if not isinstance(settings["acceleration_bounds"], bool):
        raise ValueError(
            f"backend {name!r}: setting acceleration_bounds must be true or false, "
            f"got {settings['acceleration_bounds']!r}"
        )
    options = merged_options(name, "daqp", preset, settings["options"], DAQP_TUNED)
    check_options(name, options, daqp.Model().settings)
    return options


class DaqpData(NamedTuple):
    """The hierarchical QP in DAQP's form: ``blower <= [qdot; A qdot] <= bupper``.

    Levels at ``break_points``.
    """

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    bupper: np.ndarray
    blower: np.ndarray
    break_points: np.ndarray


def break_points(nq: int) -> np.ndarray:
    """DAQP's ``break_points``: the end of each level, the box (nq simple bounds) first."""
    return np.array([nq, nq + N_RCM, nq + N_RCM + N_TIP], dtype=np.intc)


def daqp_data(
    H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> DaqpData:
    """DAQP's data from the rows ``A = [tip (3); RCM (2)]`` of the instance's order.

    The RCM level first.
    """
    rows = np.ascontiguousarray(np.vstack([A[N_TIP:], A[:N_TIP]]))
    targets = np.concatenate([b[N_TIP:], b[:N_TIP]])
    return DaqpData(
        np.ascontiguousarray(H),
        f,
        rows,
        np.concatenate([hi, targets]),
        np.concatenate([lo, targets]),
        break_points(lo.size),
    )


def task_data(inst: "Instance", h0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``f, A, b`` of the hierarchy at an instance of any formulation (:func:`levels_function`)."""
    evaluate = levels_function(inst.nq)
    out = evaluate(
        inst.J.ravel(order="F"),
        inst.v_d,
        inst.J_rcm.ravel(order="F"),
        inst.N.ravel(order="F"),
        inst.v_rcm,
        inst.JdH.ravel(order="F"),
        h0,
    )
    f, A, b = (out[start:stop] for start, stop, _ in (evaluate.spans[k] for k in ("f", "A", "b")))
    return f.copy(), A.reshape(inst.nq, N_TIP + N_RCM).T.copy(), b.copy()


def objective_matrix(nq: int, h1: float) -> np.ndarray:
    """``H = (h1 + eps) I``: the h1 term of (21), made positive definite by :data:`EPS`."""
    return (h1 + EPS) * np.eye(nq)


def task_residuals(A: np.ndarray, b: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
    """``|J_T qdot - v_d|`` and ``|N^T (J_rcm qdot - v_rcm)|`` from the rows.

    Rotation-invariant norms.
    """
    w = A @ qdot - b
    return float(np.linalg.norm(w[:N_TIP])), float(np.linalg.norm(w[N_TIP:]))


def box_residual(qdot: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """The hard level's primal residual ``max(0, max(lo - qdot), max(qdot - hi))``."""
    return float(max(0.0, np.max(lo - qdot), np.max(qdot - hi)))


def step_result(
    qdot: np.ndarray | None,
    exitflag: int,
    status: str,
    accuracy: float,
    time_us: float,
    name: str,
    rows: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    info: dict[str, Any],
) -> StepResult:
    """The status rule of a hierarchical solve (the compiled tick's C code applies the same).

    - **failed** (hold): an exit flag that is not a point (DAQP could not
      solve the hard level: an infeasible box, an error), or no finite qdot;
    - **inaccurate**: :data:`CONSTRAINED_POINT` (a level failed; DAQP returns
      the last point that satisfies the levels above it), or the box violated
      by more than ``accuracy``;
    - **solved**: :data:`OPTIMAL` or :data:`SOFT_OPTIMAL` (a lower level met as
      closely as the higher ones allow, which is the hierarchy's purpose) inside the box.

    ``rows`` is ``(A, b, lo, hi)``; ``info`` gains ``exitflag``,
    ``tip_residual`` and ``rcm_residual`` (:func:`task_residuals`).  The
    primal residual is the box's; a hierarchy has no dual residual or duality gap.
    """
    nq = rows[2].size
    if exitflag not in (OPTIMAL, SOFT_OPTIMAL, CONSTRAINED_POINT):
        return failed(f"{name}: {status}", time_us, nq)
    if qdot is None or not math.isfinite(float(np.sum(qdot))):
        return failed(f"{name}: no solution ({status})", time_us, nq)
    A, b, lo, hi = rows
    rp = box_residual(qdot, lo, hi)
    info["exitflag"] = exitflag
    info["tip_residual"], info["rcm_residual"] = task_residuals(A, b, qdot)
    if exitflag == CONSTRAINED_POINT:
        verdict, reason = Status.INACCURATE, f"{name}: {status}: a level could not be solved"
    elif rp > accuracy:
        verdict, reason = (
            Status.INACCURATE,
            f"{name}: the box is violated by {rp:.1e} (above {accuracy:g})",
        )
    else:
        verdict, reason = Status.SOLVED, ""
    return StepResult(
        qdot=np.array(qdot, dtype=float),
        status=verdict,
        solve_time_us=time_us,
        primal_residual=rp,
        reason=reason,
        x=np.array(qdot, dtype=float),
        info=info,
    )
