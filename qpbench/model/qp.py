"""Problem (22) as one CasADi graph: kinematics, (20), (21), (22) and the box.

:func:`build_qp_function` returns a ``casadi.Function``
``(q_state, qdot_prev, t, params) -> P, q, A, b, lb, ub, tip, ...`` for one formulation;
:mod:`qpbench.model.codegen` compiles it so that a control tick evaluates the
whole QP, the desired trajectory X_d(t) and the checks of the instance with
one C call.  ``params`` packs the scenario's constants (see :class:`ParamLayout`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from qpbench.model.bounds import acceleration_box, merged_box, reachable_rate, reachable_rcm_target
from qpbench.model.kinematics import Kinematics
from qpbench.model.rows import hierarchy_rows, vfi_row
from qpbench.model.trajectories import Trajectory

N_TASK = 3  # n of the paper: Cartesian dimension
N_PSI = N_TASK * N_TASK
#: Rows of the hierarchy's levels: the tip (J_T) and the RCM projected normal to the shaft (N^T
#: J_rcm).
N_TIP, N_RCM = N_TASK, N_TASK - 1
#: Regularization added to h1 in the ``hierarchy`` formulation's P (as the cascade's eps).
HIERARCHY_EPS = 1e-9
WEIGHT_NAMES = ("h0", "h1", "h2", "h3", "h4", "k1", "k2", "alpha")

#: Outputs of the QP function, in order.
QP_OUTPUTS = (
    "P",
    "q",
    "A",
    "b",
    "lb",
    "ub",
    "tip",
    "wrist",
    "E_rcm",
    "J_T",
    "J_rcm",
    "JdH",
    "mu",
    "N",
    "v_d",
    "v_rcm",
    "X_d",
    "Xd_dot",
    "checksum",
    "convexity",
)
#: Inputs of the QP function, in order: the state, the previous command, the time, the scenario's
#: constants.
QP_INPUTS = ("q_state", "qdot_prev", "t", "params")
#: ``vfi``: the cost ``VFI_SLACK_WEIGHT / 2 s^2`` of the inequality's slack s and its column
#: ``VFI_SLACK_SCALE`` in the row (:func:`_inequality_slack`): a pivot that certifies P positive
#: definite beside w_tip = 1e7 (margin 5e-9 > 1e-9) and that casadi's DAQP solves as the daqp
#: package does (to 1e-10), a cost 0.5 % of h1's, and the slack in the row's own units (m/s), so
#: that a solver's bound tolerance is the row's (a scale of 10 makes it 10 times looser, of 100
#: stalls OSQP).
VFI_SLACK_WEIGHT, VFI_SLACK_SCALE = 0.05, 1.0


@dataclass(frozen=True)
class ParamLayout:
    """Named segments of the ``params`` input of the QP function, in order.

    ``entries`` is a tuple of ``(name, size)``; :meth:`pack` builds the
    numeric vector from a mapping of those names, :meth:`split` cuts the
    symbolic one, so that no offset is counted by hand.
    """

    entries: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        """Length of ``params``."""
        return sum(size for _, size in self.entries)

    def slices(self) -> dict[str, slice]:
        """``name -> slice`` of each segment."""
        out, start = {}, 0
        for name, size in self.entries:
            out[name] = slice(start, start + size)
            start += size
        return out

    def pack(self, values: Mapping[str, Any]) -> np.ndarray:
        """The numeric ``params``; ``values[name]`` must have the segment's size."""
        parts = []
        for name, size in self.entries:
            part = np.atleast_1d(np.asarray(values[name], dtype=float)).ravel()
            if part.size != size:
                raise ValueError(f"params: {name} has {part.size} entries, expected {size}")
            parts.append(part)
        return np.concatenate(parts)

    def split(self, params: ca.SX) -> dict[str, ca.SX]:
        """The segments of the symbolic ``params`` (a scalar segment as a scalar)."""
        return {name: params[cut] for name, cut in self.slices().items()}


def param_layout(nq: int, n_trajectory: int) -> ParamLayout:
    """The layout of ``params``.

    Trocar, the weights of (20)-(21), alpha and ``soft``'s tip weight, joint limits, ``vfi``'s
    radius r, gain eta and centering weight, trajectory.

    ``qdd_max`` is the joint acceleration bound (rad/s^2, infinite where the
    bound is off) and ``dt`` the control period that turns it into a bound on
    the change of the command (:func:`acceleration_box`); ``radius`` (m) and
    ``eta`` (1/s) are ``vfi``'s tolerance r and gain (:func:`vfi_row`), ``w_c`` the weight of
    its pull to the trocar point (``[trocar] centering``).
    """
    return ParamLayout(
        (
            ("r_rcm", 3),
            *((name, 1) for name in WEIGHT_NAMES),
            ("w_tip", 1),
            ("q_min", nq),
            ("q_max", nq),
            ("qd_max", nq),
            ("qdd_max", nq),
            ("dt", 1),
            ("radius", 1),
            ("eta", 1),
            ("w_c", 1),
            ("trajectory", n_trajectory),
        )
    )


def convexity_margin(P: ca.SX) -> ca.SX:
    """Smallest pivot of the LDL^T factorization of ``P``, over ``1 + max|P_ii|``.

    Positive exactly when P is positive definite (Sylvester), so a positive
    margin certifies the QP convex.  A zero, negative or NaN margin only says
    "not certified": :func:`qpbench.backends.solution.check_instance` then runs
    its numerical test (which also accepts a semidefinite P).
    """
    D = ca.ldl(P)[0]
    scale = 1 + ca.mmax(ca.fabs(ca.diag(P)))
    return ca.mmin(D) / scale


def build_qp_function(kin: Kinematics, formulation: str, trajectory: Trajectory) -> ca.Function:
    """The QP of (21)-(22) at one state, in qpsolvers' convention, for ``formulation``.

    Inputs :data:`QP_INPUTS`: the measured joint angles ``q_state``, the
    previous command ``qdot_prev`` (not used by the formulations of (22) as
    written), the time ``t`` and ``params`` (:func:`param_layout`, for a
    trajectory of ``trajectory``'s structure).

    - X_d(t) and dX_d/dt (:meth:`qpbench.model.trajectories.Trajectory.expression`);
    - (20): ``v_d = -k1 (f1(q) - X_d) + dX_d/dt`` and ``v_rcm = -k2 E_rcm`` (desired E_rcm = 0);
    - RCM rows: ``J_rcm`` (``paper``) or ``N^T J_rcm`` (``projected``, ``condensed``);
    - (21): ``P = [[h1 I + h2 J^T J + h3 Jr^T Jr, -h0 J◇h], [-h0 (J◇h)^T, h4 K^T K]]`` with
      ``K = I kron J J^T``, ``q = [-h2 J^T v_d - h3 Jr^T v_rcm; -h4 K^T vec(I)]``;
    - (22): ``[J 0; Jr 0; 0 K] x = [v_d; v_rcm; vec(I)]``, qdot in Omega, psi free;
    - ``condensed``: psi pinned to vec((J J^T)^-1), the bilinear term becomes
      ``-h0 (J◇h psi)^T qdot = -h0 (grad log mu)^T qdot`` (17) and the h4 term vanishes;
    - ``soft``: ``condensed`` with a slack on the tip rows (:func:`_tip_slack`) and the RCM
      rows' target limited to the rates the box reaches (:func:`reachable_rcm_target`; the
      h3 penalty of (21) keeps vr: on those hard rows it is a constant);
    - ``hierarchy``: x = qdot, ``P = (h1 + eps) I``, ``q = -h0 grad log mu`` and the rows
      ``[J; Jr]`` with each level's rows turned to equal norms (:mod:`qpbench.backends.hierarchy`):
      the levels of the strict hierarchy RCM > tip > manipulability as one QP's data;
    - ``vfi``: (21) with the h3 term's weight ``w_c`` (``[trocar] centering``, 0 by default),
      ``soft``'s tip slack, and the RCM as the vector-field
      inequality ``dD/dt <= -eta (D - r^2)`` (:func:`vfi_row`, its rate limited to what the
      box reaches, :func:`reachable_rate`) with a slack ``s >= 0`` (:func:`_inequality_slack`):
      ``x = [qdot; s_tip; s]``;
    - the joint box Omega (:func:`merged_box`) intersected with the acceleration
      bounds (:func:`acceleration_box`; ``qdd_max = inf`` turns them off);
    - checks: ``checksum``, the sum of P, q, A, b and the joint box (NaN or
      inf if any entry is), and ``convexity`` (:func:`convexity_margin`).
    """
    nq = kin.nq
    q, qdot_prev, t = ca.SX.sym("q", nq), ca.SX.sym("qdot_prev", nq), ca.SX.sym("t")
    layout = param_layout(nq, trajectory.parameters().size)
    params = ca.SX.sym("params", layout.size)
    p = layout.split(params)
    r_rcm, q_min, q_max, qd_max = p["r_rcm"], p["q_min"], p["q_max"], p["qd_max"]
    h0, h1, h2, h3, h4, k1, k2, alpha = (p[name] for name in WEIGHT_NAMES)
    X_d, Xd_dot = type(trajectory).expression(t, p["trajectory"], trajectory.structure())

    tip, wrist, E_rcm, J, J_rcm, JdH, mu, N = kin.function(q, r_rcm)
    v_d = -k1 * (tip - X_d) + Xd_dot
    v_rcm = -k2 * E_rcm
    Jr, vr = (J_rcm, v_rcm) if formulation == "paper" else (N.T @ J_rcm, N.T @ v_rcm)
    P11 = h1 * ca.SX.eye(nq) + h2 * J.T @ J + h3 * Jr.T @ Jr
    q1 = -h2 * J.T @ v_d - h3 * Jr.T @ vr
    lo, hi = acceleration_box(
        *merged_box(q, q_min, q_max, qd_max, alpha), qdot_prev, p["qdd_max"], p["dt"]
    )
    grad_log_mu = JdH @ ca.vec(ca.inv(J @ J.T))  # (17); in the graph only where used
    if formulation == "hierarchy":
        P, lin = (h1 + HIERARCHY_EPS) * ca.SX.eye(nq), -h0 * grad_log_mu
        (A, b), lb, ub = hierarchy_rows(J, v_d, Jr, vr), lo, hi
    elif formulation == "vfi":
        w_c = p["w_c"]  # the h3 term of (21) with its own weight: 0 by default
        P = h1 * ca.SX.eye(nq) + h2 * J.T @ J + w_c * Jr.T @ Jr
        lin = -h2 * J.T @ v_d - w_c * Jr.T @ vr - h0 * grad_log_mu
        row, rate = vfi_row(E_rcm, J_rcm, p["radius"], p["eta"])
        rate = reachable_rate(row, rate, lo, hi)
        P, lin, A, b, lb, ub = _tip_slack(P, lin, J, row, v_d, rate, lo, hi, p["w_tip"])
        P, lin, A, lb, ub = _inequality_slack(P, lin, A, lb, ub)
    elif formulation in ("condensed", "soft"):
        P, lin = P11, q1 - h0 * grad_log_mu
        if formulation == "condensed":
            A, b, lb, ub = ca.vertcat(J, Jr), ca.vertcat(v_d, vr), lo, hi
        else:
            reached = reachable_rcm_target(Jr, vr, lo, hi)  # h3's term keeps vr: constant here
            P, lin, A, b, lb, ub = _tip_slack(P, lin, J, Jr, v_d, reached, lo, hi, p["w_tip"])
    else:
        K = ca.kron(ca.DM.eye(N_TASK), J @ J.T)
        vec_I = ca.DM(np.eye(N_TASK).ravel(order="F"))
        P = ca.blockcat([[P11, -h0 * JdH], [-h0 * JdH.T, h4 * K.T @ K]])
        lin = ca.vertcat(q1, -h4 * K.T @ vec_I)
        A = ca.blockcat(
            [[J, ca.SX(N_TASK, N_PSI)], [Jr, ca.SX(Jr.shape[0], N_PSI)], [ca.SX(N_PSI, nq), K]]
        )
        b = ca.vertcat(v_d, vr, vec_I)
        inf = ca.DM.inf(N_PSI)
        lb, ub = ca.vertcat(lo, -inf), ca.vertcat(hi, inf)
    checksum = ca.sum1(ca.vertcat(ca.vec(P), lin, ca.vec(A), b, lo, hi))
    outputs = [
        P,
        lin,
        A,
        b,
        lb,
        ub,
        tip,
        wrist,
        E_rcm,
        J,
        J_rcm,
        JdH,
        mu,
        N,
        v_d,
        v_rcm,
        X_d,
        Xd_dot,
        checksum,
        convexity_margin(P),
    ]
    return ca.Function(
        f"qp_{formulation}", [q, qdot_prev, t, params], outputs, list(QP_INPUTS), list(QP_OUTPUTS)
    )


def _tip_slack(
    P: ca.SX,
    lin: ca.SX,
    J: ca.SX,
    Jr: ca.SX,
    v_d: ca.SX,
    vr: ca.SX,
    lo: ca.SX,
    hi: ca.SX,
    w_tip: ca.SX,
) -> tuple[ca.SX, ...]:
    """``soft``: the condensed QP with a slack s on the tip rows, weighted by ``w_tip``.

    ``x = [qdot; s]``, cost ``1/2 qdot^T P qdot + lin^T qdot + w_tip/2 |s|^2``,
    ``J qdot - s = v_d`` and the RCM rows ``Jr qdot = vr`` hard, s free: feasible
    whenever the RCM rows are within the box, which ``vr`` of
    :func:`reachable_rcm_target` always is.
    """
    n_tip, nq = J.shape
    P = ca.blockcat([[P, ca.SX(nq, n_tip)], [ca.SX(n_tip, nq), w_tip * ca.SX.eye(n_tip)]])
    A = ca.blockcat([[J, -ca.SX.eye(n_tip)], [Jr, ca.SX(Jr.shape[0], n_tip)]])
    inf = ca.DM.inf(n_tip)
    return (
        P,
        ca.vertcat(lin, ca.SX(n_tip, 1)),
        A,
        ca.vertcat(v_d, vr),
        ca.vertcat(lo, -inf),
        ca.vertcat(hi, inf),
    )


def _inequality_slack(P: ca.SX, lin: ca.SX, A: ca.SX, lb: ca.SX, ub: ca.SX) -> tuple[ca.SX, ...]:
    """The last row ``a x = b`` of ``A x = b`` made ``a x <= b``: ``a x + sigma s = b``, ``s >= 0``.

    ``x = [x; s]`` with ``sigma = VFI_SLACK_SCALE``, the cost
    ``VFI_SLACK_WEIGHT / 2 s^2`` (P stays positive definite and certified:
    :func:`convexity_margin`) and the bound ``0 <= s`` in the box, so that
    every backend that solves ``A x = b, lb <= x <= ub`` solves the
    inequality.  Where the row is active s = 0 and the answer is the
    inequality QP's; where it is not, the cost of the rate slack
    ``r_s = sigma s`` shifts qdot by at most ``w |a| r_s / h1`` with
    ``w = VFI_SLACK_WEIGHT / sigma^2`` (5e-5 rad/s: r_s ~ 1 cm/s, |a| <= 1,
    h1 = 10, w = 0.05), a pull towards the boundary of 0.5 % of the
    regularization's weight.  ``b`` is unchanged.
    """
    m, n = A.shape
    column = ca.SX(m, 1)
    column[m - 1] = VFI_SLACK_SCALE
    P = ca.blockcat([[P, ca.SX(n, 1)], [ca.SX(1, n), ca.SX(VFI_SLACK_WEIGHT)]])
    return P, ca.vertcat(lin, 0), ca.horzcat(A, column), ca.vertcat(lb, 0), ca.vertcat(ub, ca.inf)


def build_residual_function(n: int, m: int) -> ca.Function:
    """qpsolvers' optimality residuals of ``x, y, z_box``.

    For a QP with n variables and m equalities.

    ``(P, q, A, b, lb, ub, x, y, z_box) -> (r_p, r_d, gap)`` with
    ``r_p = max(0, |A x - b|_inf, max(lb - x), max(x - ub))``,
    ``r_d = |P x + q + A^T y + z_box|_inf`` and
    ``gap = |x^T P x + q^T x + b^T y + lb^T min(z_box, 0) + ub^T max(z_box, 0)|``
    over the finite bounds, as ``qpsolvers.Solution`` defines them.
    """
    P, A = ca.SX.sym("P", n, n), ca.SX.sym("A", m, n)
    q, b, lb, ub = ca.SX.sym("q", n), ca.SX.sym("b", m), ca.SX.sym("lb", n), ca.SX.sym("ub", n)
    x, y, z = ca.SX.sym("x", n), ca.SX.sym("y", m), ca.SX.sym("z_box", n)
    Px = P @ x
    r_p = ca.fmax(0, ca.fmax(ca.norm_inf(A @ x - b), ca.fmax(ca.mmax(lb - x), ca.mmax(x - ub))))
    r_d = ca.norm_inf(Px + q + A.T @ y + z)
    finite_lb = ca.if_else(lb > -1e300, lb, 0)
    finite_ub = ca.if_else(ub < 1e300, ub, 0)
    gap = ca.fabs(
        ca.dot(x, Px)
        + ca.dot(q, x)
        + ca.dot(b, y)
        + ca.dot(finite_lb, ca.fmin(z, 0))
        + ca.dot(finite_ub, ca.fmax(z, 0))
    )
    return ca.Function(
        f"residuals_{n}_{m}",
        [P, q, A, b, lb, ub, x, y, z],
        [r_p, r_d, gap],
        ["P", "q", "A", "b", "lb", "ub", "x", "y", "z_box"],
        ["r_p", "r_d", "gap"],
    )
