"""Strict-priority (lexicographic) cascade of the three tasks of (22): RCM > tip > manipulability.

Problem (22) of Hu et al. weighs the tasks in one QP, (21), with the tip
and RCM tasks as hard equalities: where they cannot both hold inside the
joint box (a target faster than the velocity limits allow) the QP is
infeasible and the robot holds.  The cascade solves one QP per priority
level instead, each level minimizing its own task's residual subject to
the optimal residuals of the levels above (Kanoun, Lamiraux, Wieber, IEEE
T-RO 2011; Escande, Mansard, Wieber, IJRR 2014), so that a lower task gives
way to a higher one and the RCM is never traded for the tip.

With ``Jr = N^T J_rcm`` and ``vr = N^T v_rcm`` (the RCM rows of (20)
projected on the plane normal to the shaft: 2 rows of full rank, while the
paper's 3 rows have rank 2 because E_rcm (2) is always normal to the
shaft), ``J = J_T`` and ``v_d`` of (20), the joint box ``lo <= qdot <= hi``
of the instance (Omega of Section III-B, with whatever the formulation adds
to it) and a small regularization ``eps``:

1. RCM: ``min 1/2 |w1|^2 + eps/2 |qdot|^2`` s.t. ``Jr qdot - w1 = vr``, box;
2. tip: ``min 1/2 |w2|^2 + eps/2 |qdot|^2`` s.t. ``Jr qdot = vr + w1*``,
   ``J qdot - w2 = v_d``, box;
3. manipulability, the h0 and h1 terms of (21) with psi eliminated as in
   the ``condensed`` form, (17): ``min 1/2 (h1 + eps) |qdot|^2 - h0 (grad log mu)^T qdot``
   s.t. ``Jr qdot = vr + w1*``, ``J qdot = v_d + w2*``, box.

Each level is a QP in qpsolvers' convention (:class:`LevelQP`, x = [qdot; w]
with free slacks), handed as an :class:`~qpbench.model.instance.Instance` to a QP
backend of its own (:func:`cascade`).  A level's optimal residual is taken
at its qdot clipped to the box (a solver may overstep a bound by its
tolerance), ``x_k``: the next level's equalities are ``A x = A x_k``, so
``x_k`` is a feasible point of it by construction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import qpsolvers

from qpbench.backends.base import Status, StepResult, failed
from qpbench.model.kinematics import grad_log_manipulability
from qpbench.model.instance import Instance
from qpbench.model.bounds import acceleration_box

if TYPE_CHECKING:
    from qpbench.backends.base import Backend
    from qpbench.model.problem import Problem

#: The priority levels, highest first.
LEVELS = ("rcm", "tip", "manipulability")
#: Default regularization eps of the levels (a fraction of the slacks' unit weight).
DEFAULT_EPS = 1e-9


@dataclass(frozen=True)
class Tasks:
    """The three tasks of (22) at one state, read from an instance.

    Attributes
    ----------
    J, v_d : ndarray
        Tip Jacobian J_T (3 x nq) of (4) and desired tip velocity of (20).
    Jr, vr : ndarray
        RCM rows projected normal to the shaft, ``N^T J_rcm`` (2 x nq) and ``N^T v_rcm`` (20).
    lo, hi : ndarray
        The instance's joint box on qdot (nq each).
    grad : ndarray
        ``grad_q log mu = (J_T◇h) vec((J_T J_T^T)^-1)``, (17)-(18).
    """

    J: np.ndarray
    v_d: np.ndarray
    Jr: np.ndarray
    vr: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    grad: np.ndarray

    @property
    def nq(self) -> int:
        """Number of joints."""
        return self.J.shape[1]


def tasks(inst: Instance, box: tuple[np.ndarray, np.ndarray] | None = None) -> Tasks:
    """The :class:`Tasks` of ``inst``, whatever its formulation (the RCM rows always projected).

    ``box`` replaces the instance's joint box ``(inst.lb[:nq], inst.ub[:nq])``.
    """
    nq = inst.nq
    N = inst.N
    lo, hi = (inst.lb[:nq], inst.ub[:nq]) if box is None else box
    return Tasks(
        J=inst.J,
        v_d=inst.v_d,
        Jr=N.T @ inst.J_rcm,
        vr=N.T @ inst.v_rcm,
        lo=lo,
        hi=hi,
        grad=grad_log_manipulability(inst.J, inst.JdH),
    )


def task_box(
    inst: Instance, problem: "Problem", acceleration_bounds: bool
) -> tuple[np.ndarray, np.ndarray] | None:
    """The joint box of the hierarchy's levels: the instance's, with the acceleration bounds added.

    The bounds ``|qdot - qdot_prev| <= qdd_max dt`` of the problem's robot
    (:func:`qpbench.model.bounds.acceleration_box`) are added where
    ``acceleration_bounds`` asks for them and the formulation's box has none
    (``projected``; ``soft`` and ``hierarchy`` have them already): a hierarchy
    that never holds still loses the trocar on the dynamic plant when its
    commands jump faster than the joints can follow (``docs/backends.md``).
    None: the instance's box as it is.
    """
    if not acceleration_bounds or problem.accelerations_bounded:
        return None
    nq = inst.nq
    previous = np.zeros(nq) if inst.qdot_prev is None else inst.qdot_prev
    return acceleration_box(
        inst.lb[:nq], inst.ub[:nq], previous, problem.qdd_max, problem.dt, xp=np
    )


#: One level's QP, ``min 1/2 x^T P x + q^T x`` s.t. ``A x = b``, ``lb <= x <= ub``: qpsolvers' own
#: problem type.
LevelQP = qpsolvers.Problem


def level_problem(
    P: np.ndarray, q: np.ndarray, A: np.ndarray, b: np.ndarray, lb: np.ndarray, ub: np.ndarray
) -> LevelQP:
    """A level's QP with equalities and a box only (no inequality rows G x <= h)."""
    return qpsolvers.Problem(P, q, A=A, b=b, lb=lb, ub=ub)


def slack_level(
    t: Tasks, kept: tuple[np.ndarray, np.ndarray], task: tuple[np.ndarray, np.ndarray], eps: float
) -> LevelQP:
    """``min 1/2 |w|^2 + eps/2 |qdot|^2`` s.t. ``K qdot = k``, ``T qdot - w = v``, box.

    x = [qdot; w], w free.

    Parameters
    ----------
    t
        The tasks (for the box and nq).
    kept
        ``(K, k)``: the higher levels' rows and their optimal values (0 rows for the first level).
    task
        ``(T, v)``: this level's task rows and target.
    eps
        Regularization of qdot, so that P is positive definite and the level's qdot unique.
    """
    (K, k), (T, v) = kept, task
    nq, nw, nk = t.nq, T.shape[0], K.shape[0]
    P = np.diag(np.concatenate([np.full(nq, eps), np.ones(nw)]))
    A = np.zeros((nk + nw, nq + nw))
    A[:nk, :nq], A[nk:, :nq], A[nk:, nq:] = K, T, -np.eye(nw)
    free = np.full(nw, np.inf)
    return level_problem(
        P,
        np.zeros(nq + nw),
        A,
        np.concatenate([k, v]),
        np.concatenate([t.lo, -free]),
        np.concatenate([t.hi, free]),
    )


def rcm_level(t: Tasks, eps: float) -> LevelQP:
    """Level 1: the least RCM residual ``w1 = Jr qdot - vr`` inside the box."""
    return slack_level(t, (np.zeros((0, t.nq)), np.zeros(0)), (t.Jr, t.vr), eps)


def tip_level(t: Tasks, x1: np.ndarray, eps: float) -> LevelQP:
    """Level 2: the least tip residual ``w2 = J qdot - v_d``.

    Keeping ``Jr qdot = Jr x1 = vr + w1*``.
    """
    return slack_level(t, (t.Jr, t.Jr @ x1), (t.J, t.v_d), eps)


def manipulability_level(t: Tasks, x2: np.ndarray, h0: float, h1: float, eps: float) -> LevelQP:
    """Level 3: ``min 1/2 (h1 + eps) |qdot|^2 - h0 (grad log mu)^T qdot`` (17), (21).

    Keeping both tasks at ``x2``.

    The equalities are ``[Jr; J] qdot = [Jr; J] x2 = [vr + w1*; v_d + w2*]``;
    eps keeps P positive definite where h1 = 0.  Where both tasks hold
    exactly (w1* = w2* = 0) this is the ``condensed`` QP: its h2 and h3
    terms of (21) vanish on its feasible set.
    """
    A = np.vstack([t.Jr, t.J])
    return level_problem(
        (h1 + eps) * np.eye(t.nq), -h0 * t.grad, A, A @ x2, t.lo.copy(), t.hi.copy()
    )


def level_instance(inst: Instance, qp: LevelQP, level: str) -> Instance:
    """``qp`` as an (uncertified) :class:`Instance` at the state of ``inst``, for a QP backend.

    The kinematic fields are those of ``inst``; x starts with qdot, so the
    backend's ``qdot = x[:nq]`` is the level's qdot.
    """
    # level_problem sets all four
    assert qp.A is not None and qp.b is not None and qp.lb is not None and qp.ub is not None
    return Instance(
        formulation=f"lexicographic:{level}",
        t=inst.t,
        q_state=inst.q_state,
        P=qp.P,
        q=qp.q,
        A=qp.A,
        b=qp.b,
        lb=qp.lb,
        ub=qp.ub,
        J=inst.J,
        J_rcm=inst.J_rcm,
        JdH=inst.JdH,
        N=inst.N,
        mu=inst.mu,
        tip=inst.tip,
        wrist=inst.wrist,
        rcm_error=inst.rcm_error,
        X_d=inst.X_d,
        v_d=inst.v_d,
        v_rcm=inst.v_rcm,
    )


def level_record(level: str, step: StepResult, residual: float) -> dict[str, Any]:
    """What ``info["levels"]`` says about one level.

    Its status, task residual |w*| and its QP's residuals.
    """
    return {
        "level": level,
        "status": step.status.value,
        "task_residual": residual,
        "reason": step.reason,
        "primal_residual": step.primal_residual,
        "dual_residual": step.dual_residual,
        "duality_gap": step.duality_gap,
        "iterations": step.iterations,
        "solve_time_us": step.solve_time_us,
    }


def cascade(
    inst: Instance,
    solvers: Sequence["Backend"],
    weights: Mapping[str, float],
    eps: float,
    dt: float,
    name: str,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> StepResult:
    """Solve the three levels in turn, each by its own backend of ``solvers``; never raises.

    Returns the last level's qdot.  Failure modes: level 1 fails -> a
    failed step (hold); level 2 or 3 fails -> the previous level's qdot (it
    satisfies the higher priorities) with status inaccurate and a reason
    naming the level.  A level that is inaccurate makes the step inaccurate.
    ``solve_time_us`` and ``iterations`` are summed over the levels that
    ran; the residuals are the largest of their QPs'; ``info["levels"]``
    has one :func:`level_record` per level that ran, ``info["rcm_residual"]``
    and ``info["tip_residual"]`` are |Jr qdot - vr| and |J qdot - v_d| of the command.
    ``box`` replaces the instance's joint box (:func:`tasks`).
    """
    t = tasks(inst, box)
    steps: list[StepResult] = []
    records: list[dict[str, Any]] = []
    anchor: np.ndarray | None = None
    reason = ""
    for k, level in enumerate(LEVELS):
        qp = level_qp(t, level, anchor, weights, eps)
        step = solvers[k].step(level_instance(inst, qp, level), dt)
        if not step.ok:
            reason = f"{name}: level {k + 1} ({level}) failed: {step.reason}"
            records.append(level_record(level, step, math.nan))
            steps.append(step)
            break
        anchor = np.clip(step.qdot, t.lo, t.hi)
        records.append(level_record(level, step, task_residual(t, level, anchor)))
        steps.append(step)
    return combine(steps, records, reason, t, inst.nq, name)


def task_residual(t: Tasks, level: str, x: np.ndarray) -> float:
    """|w| of ``level``'s task at qdot = ``x``.

    |Jr x - vr| (rcm), |J x - v_d| (tip); NaN for manipulability.
    """
    if level == "rcm":
        return float(np.linalg.norm(t.Jr @ x - t.vr))
    if level == "tip":
        return float(np.linalg.norm(t.J @ x - t.v_d))
    return math.nan


def level_qp(
    t: Tasks, level: str, anchor: np.ndarray | None, weights: Mapping[str, float], eps: float
) -> LevelQP:
    """The QP of ``level`` given the previous level's box-clipped qdot ``anchor``.

    ``anchor`` is None for the first level.
    """
    if level == "rcm":
        return rcm_level(t, eps)
    assert anchor is not None  # every level after the first has the previous level's qdot
    if level == "tip":
        return tip_level(t, anchor, eps)
    return manipulability_level(t, anchor, weights["h0"], weights["h1"], eps)


def combine(
    steps: list[StepResult],
    records: list[dict[str, Any]],
    reason: str,
    t: Tasks,
    nq: int,
    name: str,
) -> StepResult:
    """The cascade's :class:`StepResult` from its levels' steps.

    See :func:`cascade` for the rules.
    """
    time_us = float(sum(s.solve_time_us for s in steps))
    iterations = int(sum(s.iterations for s in steps))
    internal = [s.info.get("internal_us", math.nan) for s in steps]
    info: dict[str, Any] = {
        "levels": records,
        "internal_us": float(sum(internal)),
        "setup": any(s.info.get("setup", False) for s in steps),
    }
    good = [s for s in steps if s.ok]
    if not good:
        result = failed(reason, time_us, nq)
        result.iterations, result.info = iterations, info
        return result
    last = good[-1]
    qdot = last.qdot.copy()
    info["rcm_residual"], info["tip_residual"] = (
        task_residual(t, "rcm", qdot),
        task_residual(t, "tip", qdot),
    )
    info["level"] = len(good)
    inaccurate = [
        f"{name}: level {LEVELS.index(r['level']) + 1} ({r['level']}) inaccurate: {r['reason']}"
        for r, s in zip(records, steps)
        if s.status is Status.INACCURATE
    ]
    reasons = [reason] if reason else []
    status = Status.INACCURATE if reasons or inaccurate else Status.SOLVED
    return StepResult(
        qdot=qdot,
        status=status,
        solve_time_us=time_us,
        iterations=iterations,
        primal_residual=_largest(s.primal_residual for s in good),
        dual_residual=_largest(s.dual_residual for s in good),
        duality_gap=_largest(s.duality_gap for s in good),
        reason="; ".join(reasons + inaccurate),
        x=qdot,
        info=info,
    )


def _largest(values: Any) -> float | None:
    """The largest of ``values`` that are not None; None if all are."""
    present = [v for v in values if v is not None]
    return max(present) if present else None
