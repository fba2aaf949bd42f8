"""``nullspace``: the classical task-priority baseline the paper compares with (not a QP).

Three tasks in strict priority (Nakamura, Hanafusa, Yoshikawa 1987;
Siciliano and Slotine 1991), with damped least-squares pseudo-inverses
``M^+ = M^T (M M^T + lambda^2 I)^-1`` (by SVD, singular values below 1e-10
of the largest dropped):

1. tool tip, (4) and (20): ``qdot1 = J_T^+ v_d``, null-space projector
   ``N1 = I - J_T^+ J_T``;
2. RCM in the tip task's null space: with the instance's RCM rows
   ``J_r = A[3:3+n_rcm, :nq]``, ``v_r = b[3:3+n_rcm]`` (``J_rcm``, ``v_rcm`` for
   ``paper``, ``N^T J_rcm``, ``N^T v_rcm`` otherwise),
   ``qdot2 = qdot1 + (J_r N1)^+ (v_r - J_r qdot1)`` and
   ``N2 = N1 - (J_r N1)^+ (J_r N1)``;
3. manipulability in the remaining null space: ``qdot3 = qdot2 + k N2 grad``,
   ``grad = grad_q log mu = (J_T◇h) vec((J_T J_T^T)^-1)``, (17)-(18);

then ``qdot = clip(qdot3, lb[:nq], ub[:nq])``, the joint box Omega.  A box
with the acceleration bounds (``soft``, ``vfi``, ``[limits]
acceleration_bounds``) binds at almost every tick, and the clipped command
meets neither task (``soft`` on the nominal sinusoid lost the trocar by
1.16 m): such problems are refused at ``reset`` (``Backend.box_refusal``).

Settings
--------
``damping`` (1e-6)
    lambda of the damped pseudo-inverses.
``manipulability_gain`` (None)
    k; None takes ``h0 / h1`` of the scenario, the step that maximizes
    ``h0 grad^T qdot - h1/2 |qdot|^2``, i.e. the same weight of the
    manipulability term as in the QP's cost (21).

The step reports as primal residual the largest violation of the task
rows ``|J_T qdot - v_d|`` and ``|J_r qdot - v_r|`` (infinity norm), and in
``info`` how many joints the box clipped.  Dual residual and gap are not
defined.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from qpbench.backends.base import Backend, Status, StepResult, failed
from qpbench.model.kinematics import grad_log_manipulability
from qpbench.backends.solution import check_instance
from qpbench.common.timing import Timer

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("nullspace",)
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "baseline"
REQUIRES = ()


N_TIP = 3  # rows of the tip task at the top of A
RCOND = 1e-10  # relative numerical rank threshold of the pseudo-inverses


def damped_pinv(M: np.ndarray, damping: float, rcond: float = RCOND) -> np.ndarray:
    """Damped least-squares pseudo-inverse ``M^T (M M^T + damping^2 I)^-1``, by SVD.

    Singular values below ``rcond`` times the largest are dropped first: the
    paper's 3 RCM rows have rank 2 in the tip task's null space by
    construction (E_rcm is normal to the shaft), and damping alone would
    amplify their rounding-level third singular value (~1e-14) into the tip task.
    """
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    gain = np.where(s > rcond * s[0], s / (s * s + damping * damping), 0.0)
    return (Vt.T * gain) @ U.T


def task_priority(
    J: np.ndarray,
    v_d: np.ndarray,
    J_r: np.ndarray,
    v_r: np.ndarray,
    secondary: np.ndarray,
    damping: float,
) -> np.ndarray:
    """qdot of the three-level task priority: tip, RCM in its null space, ``secondary`` in both."""
    eye = np.eye(J.shape[1])
    J_pinv = damped_pinv(J, damping)
    qdot1 = J_pinv @ v_d
    N1 = eye - J_pinv @ J
    M = J_r @ N1
    M_pinv = damped_pinv(M, damping)
    qdot2 = qdot1 + M_pinv @ (v_r - J_r @ qdot1)
    N2 = N1 - M_pinv @ M
    return qdot2 + N2 @ secondary


class Nullspace(Backend):
    """Task-priority inverse kinematics with damped pseudo-inverses, clipped to the joint box."""

    name = "nullspace"
    is_qp = False
    kind = "baseline"
    inequality_refusal = "the task-priority method solves its tasks as equalities"
    box_refusal = (
        "it can only clip its command to the box, whose acceleration bounds bind from rest "
        "(0.011 rad/s per joint), and the clipped command meets neither task"
    )
    #: Its tasks are met as far as the damped pseudo-inverses and the clip allow: it claims the box.
    claims_equalities = False
    defaults: ClassVar[dict[str, Any]] = {"damping": 1e-6, "manipulability_gain": None}

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """qdot from the instance's Jacobians and task velocities; the box only clips."""
        reason = check_instance(inst, convex=False)
        if reason:
            return failed(f"{self.name}: {reason}")
        n_r, nq = inst.n_rcm, inst.J.shape[1]
        J_r, v_r = inst.A[N_TIP : N_TIP + n_r, :nq], inst.b[N_TIP : N_TIP + n_r]
        lb, ub = inst.lb[:nq], inst.ub[:nq]
        with Timer() as timer:
            secondary = self._gain() * grad_log_manipulability(inst.J, inst.JdH)
            free = task_priority(inst.J, inst.v_d, J_r, v_r, secondary, self.settings["damping"])
            qdot = np.clip(free, lb, ub)
        residual = max(np.abs(inst.J @ qdot - inst.v_d).max(), np.abs(J_r @ qdot - v_r).max())
        clipped = int(np.count_nonzero(qdot != free))
        return StepResult(
            qdot=qdot,
            status=Status.SOLVED,
            solve_time_us=timer.us,
            primal_residual=float(residual),
            info={"clipped": clipped, "unclipped": free},
        )

    def _gain(self) -> float:
        gain = self.settings["manipulability_gain"]
        if gain is not None:
            return float(gain)
        if self.problem is None:
            raise RuntimeError(
                "nullspace: reset(problem, q) before step, or give manipulability_gain"
            )
        return self.problem.weights["h0"] / self.problem.weights["h1"]


BACKENDS = {Nullspace.name: Nullspace}
