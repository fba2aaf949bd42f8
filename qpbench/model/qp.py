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
from types import ModuleType
from typing import Any

import casadi as ca
import numpy as np

from qpbench.model.kinematics import Kinematics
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
#: Fraction of the inscribed radius of the reachable RCM rates that ``soft``'s RCM target may
#: use (:func:`reachable_rcm_target`): strictly inside, so that the RCM rows and the box never
#: meet in one point only.
RCM_REACH_MARGIN = 0.9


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

    Trocar, the weights of (20)-(21), alpha and ``soft``'s tip weight, joint limits, trajectory.

    ``qdd_max`` is the joint acceleration bound (rad/s^2, infinite where the
    bound is off) and ``dt`` the control period that turns it into a bound on
    the change of the command (:func:`acceleration_box`).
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


def merged_box(
    q: Any, q_min: Any, q_max: Any, qd_max: Any, alpha: Any, xp: ModuleType = ca
) -> tuple[Any, Any]:
    """Joint box Omega (Section III-B).

    ``max(-qd_max, alpha (q_min - q)) <= qdot <= min(qd_max, alpha (q_max - q))``.

    Where q is beyond a limit by more than qd_max / alpha the two bounds
    cross; the lower one is then lowered to the upper one, so that the box
    only asks to move back inside.  ``xp`` is ``casadi`` (symbols, the
    compiled graph) or ``numpy`` (arrays): one formula, the same numbers
    (``fmin``/``fmax`` and IEEE arithmetic are exact in both).
    """
    hi = xp.fmin(qd_max, alpha * (q_max - q))
    lo = xp.fmin(xp.fmax(-qd_max, alpha * (q_min - q)), hi)
    return lo, hi


def acceleration_box(
    lo: Any, hi: Any, qdot_prev: Any, qdd_max: Any, dt: Any, xp: ModuleType = ca
) -> tuple[Any, Any]:
    """The joint box ``[lo, hi]`` intersected with the acceleration bounds.

    The bounds: ``|qdot - qdot_prev| <= qdd_max dt``.

    ``lo2 = min(max(qdot_prev - qdd_max dt, lo), hi)`` and
    ``hi2 = max(min(qdot_prev + qdd_max dt, hi), lo)``: the intersection when
    it is not empty; when it is (a previous command outside the box, e.g.
    after the joint limits moved it), the point of ``[lo, hi]`` nearest to
    the acceleration interval, so that the position and velocity limits keep
    priority and the box never crosses.  With ``qdd_max = inf`` (bounds off)
    it returns ``lo, hi`` exactly.
    """
    step = qdd_max * dt
    lo2 = xp.fmin(xp.fmax(qdot_prev - step, lo), hi)
    hi2 = xp.fmax(xp.fmin(qdot_prev + step, hi), lo)
    return lo2, hi2


def reachable_rcm_target(
    Jr: Any, vr: Any, lo: Any, hi: Any, margin: float = RCM_REACH_MARGIN
) -> Any:
    """The RCM rows' target ``vr`` limited to RCM rates that a ``qdot`` of the box reaches.

    The rates ``Jr qdot`` of the box ``lo <= qdot <= hi`` form the zonotope
    ``Z = c + sum_i [-1, 1] g_i`` with centre ``c = Jr (lo + hi) / 2`` and
    generators ``g_i = Jr[:, i] (hi_i - lo_i) / 2`` (2-vectors: the RCM rows
    are projected normal to the shaft).  Its support function is
    ``h(u) = u . c + sum_i |u . g_i|``.  On a centrally symmetric polygon the
    least of ``h(u) - u . c`` over unit u -- the radius rho of the largest
    disk about c inside Z -- is reached at an edge normal ``g_j^perp / |g_j|``,
    so ``rho = min_j sum_i |g_j x g_i| / |g_j|`` over the nonzero generators
    (0 when Z is a point or a segment).  The target is

    - ``vr`` itself where ``|vr - c| <= margin rho``, bit for bit, so that
      nothing changes where the RCM rows of (20) are reachable;
    - else ``c + margin rho (vr - c) / |vr - c|``, the point of that disk
      nearest to ``vr``.

    So ``Jr qdot = target`` has a solution in the box at every state: the task
    scaling of Flacco, De Luca and Khatib (IEEE T-RO 31(3), 2015) with the box
    of the acceleration bounds.  Its residual against ``vr`` is
    ``max(0, |vr - c| - margin rho)``, between the least one the box allows
    (the first level of :mod:`qpbench.backends.lexicographic`) and that plus
    ``R - margin rho``, R the largest ``|z - c|`` over Z.

    ``Jr`` (2 x nq), ``vr`` (2), ``lo`` and ``hi`` (nq) are CasADi SX, or DM
    to evaluate the same code numerically (``tests/test_soft.py``).
    """
    half, c = (hi - lo) / 2, Jr @ ((lo + hi) / 2)
    G = Jr @ ca.diag(half)
    norms = ca.sqrt(ca.sum1(G**2)).T
    cross = ca.fabs(G[0, :].T @ G[1, :] - G[1, :].T @ G[0, :])  # (j, i): |g_j x g_i|
    support = ca.sum2(cross) / ca.fmax(norms, _TINY) + (norms <= 0) * _HUGE  # g_j = 0: no edge
    rho = ca.if_else(ca.mmax(norms) > 0, ca.mmin(support), 0)
    d = vr - c
    dist, reach = ca.norm_2(d), margin * rho
    return ca.if_else(dist <= reach, vr, c + reach / ca.fmax(dist, _TINY) * d)


#: Floor of the denominators of :func:`reachable_rcm_target` (no 0/0 in a branch not taken).
_TINY = 1e-300
#: A support value (m/s) above every real one, for the generators that are zero.
_HUGE = 1e300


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
    if formulation == "hierarchy":
        grad_log_mu = JdH @ ca.vec(ca.inv(J @ J.T))
        P, lin = (h1 + HIERARCHY_EPS) * ca.SX.eye(nq), -h0 * grad_log_mu
        (A, b), lb, ub = hierarchy_rows(J, v_d, Jr, vr), lo, hi
    elif formulation in ("condensed", "soft"):
        grad_log_mu = JdH @ ca.vec(ca.inv(J @ J.T))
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


def _rotate(T: Any, v: Any, i: int, j: int, angle: Any) -> tuple[Any, Any]:
    """Rows i and j of ``T`` and entries of ``v`` turned by the Givens rotation of ``angle``."""
    c, s = ca.cos(angle), ca.sin(angle)
    Ti, Tj, vi, vj = T[i, :], T[j, :], v[i], v[j]
    T[i, :], T[j, :] = c * Ti + s * Tj, c * Tj - s * Ti
    v[i], v[j] = c * vi + s * vj, c * vj - s * vi
    return T, v


def _angle(T: Any, i: int, j: int, target: Any | None) -> Any:
    """The rotation of rows i, j after which row i has squared norm ``target``.

    ``target`` None: the two equal.

    With ``a = |T_i|^2``, ``b = |T_j|^2``, ``g = T_i . T_j``, the rotated row i
    has ``(a + b)/2 + (a - b)/2 cos 2t + g sin 2t``; equal norms need
    ``tan 2t = -(a - b) / (2 g)``, a target ``m`` between a and b needs
    ``R cos(2t - phi) = m - (a + b)/2`` with ``R = |((a - b)/2, g)|``.
    """
    a, b, g = ca.dot(T[i, :], T[i, :]), ca.dot(T[j, :], T[j, :]), ca.dot(T[i, :], T[j, :])
    if target is None:
        return 0.5 * ca.atan2(b - a, 2 * g)
    half, radius = (a - b) / 2, ca.sqrt(((a - b) / 2) ** 2 + g**2)
    ratio = ca.if_else(radius > 0, (target - (a + b) / 2) / ca.fmax(radius, 1e-300), 0)
    return 0.5 * (ca.atan2(g, half) + ca.acos(ca.fmin(1, ca.fmax(-1, ratio))))


def equal_norm_rows(T: Any, v: Any) -> tuple[Any, Any]:
    """``(U T, U v)`` with U orthogonal and the rows of ``U T`` of equal norm.

    1 to 3 rows; CasADi SX.

    Givens rotations without branches (Schur-Horn): for two rows, one
    rotation equalizes them; for three, rows 0 and 1 are equalized, then
    rows 0 and 2 turned until row 0 has the mean squared norm (which lies
    between theirs), then rows 1 and 2 equalized (their sum is twice the mean).
    ``|U (T x - v)| = |T x - v|`` for every x: the level's least squares is unchanged.
    """
    k = T.shape[0]
    if k == 1:
        return T, v
    if k not in (2, 3):
        raise ValueError(f"equal_norm_rows: {k} rows; the hierarchy's levels have 1 to 3")
    T, v = ca.SX(T), ca.SX(v)
    T, v = _rotate(T, v, 0, 1, _angle(T, 0, 1, None))
    if k == 3:
        mean = ca.sumsqr(T) / 3
        T, v = _rotate(T, v, 0, 2, _angle(T, 0, 2, mean))
        T, v = _rotate(T, v, 1, 2, _angle(T, 1, 2, None))
    return T, v


def hierarchy_rows(J: Any, v_d: Any, Jr: Any, vr: Any) -> tuple[Any, Any]:
    """The instance's rows ``[J_T; N^T J_rcm]`` and targets.

    Each level's rows of equal norm (SX).
    """
    tip, v_tip = equal_norm_rows(J, v_d)
    rcm, v_rcm = equal_norm_rows(Jr, vr)
    return ca.vertcat(tip, rcm), ca.vertcat(v_tip, v_rcm)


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
