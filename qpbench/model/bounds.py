"""The joint box Omega of (22), its acceleration bounds, and what a box reaches.

:func:`merged_box` and :func:`acceleration_box` are the box of every formulation;
:func:`reachable_rcm_target` (``soft``) and :func:`reachable_rate` (``vfi``) limit a
task's target to what a command inside the box can reach, so that those formulations are
feasible at every state.
"""

from __future__ import annotations
from types import ModuleType
from typing import Any
import casadi as ca


#: Fraction of the inscribed radius of the reachable RCM rates that ``soft``'s RCM target may
#: use (:func:`reachable_rcm_target`): strictly inside, so that the RCM rows and the box never
#: meet in one point only.
RCM_REACH_MARGIN = 0.9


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
    to evaluate the same code numerically (``tests/integration/test_soft.py``).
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


def reachable_rate(row: Any, rate: Any, lo: Any, hi: Any, margin: float = RCM_REACH_MARGIN) -> Any:
    """``rate`` raised to what a ``qdot`` of the box reaches: ``row qdot <= rate`` always feasible.

    Over the box ``lo <= qdot <= hi`` the rates ``row qdot`` fill the
    interval ``c +- w`` with ``c = row (lo + hi) / 2`` and
    ``w = |row| (hi - lo) / 2`` (the one-row case of
    :func:`reachable_rcm_target`'s zonotope).  The bound is
    ``max(rate, c - margin w)``: ``rate`` itself, bit for bit, where the box
    reaches it with the same margin as ``soft``'s RCM target, else the
    fastest approach of the trocar the box allows, a fraction ``margin`` of
    the way from the centre's rate to the interval's end (the task scaling of
    Flacco, De Luca and Khatib, IEEE T-RO 31(3), 2015).  SX or DM.
    """
    c = row @ ((lo + hi) / 2)
    w = ca.fabs(row) @ ((hi - lo) / 2)
    return ca.fmax(rate, c - margin * w)
