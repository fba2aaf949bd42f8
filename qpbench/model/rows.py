"""Rows of the formulations beyond (22): ``vfi``'s inequality and the hierarchy's levels.

:func:`vfi_row` is the RCM as a vector-field inequality (Marinho et al., T-RO 2019);
:func:`hierarchy_rows` stacks the strict hierarchy's tip and RCM levels, each turned to rows of
equal norms (:func:`equal_norm_rows`: DAQP normalizes a level's rows, which would otherwise
change its least-squares problem).
"""

from __future__ import annotations
from typing import Any
import casadi as ca


def vfi_row(E_rcm: Any, J_rcm: Any, radius: Any, eta: Any) -> tuple[Any, Any]:
    """The RCM as a vector-field inequality ``row qdot <= rate`` (Marinho et al., T-RO 2019).

    ``|E_rcm|`` of (2) is the distance from the trocar point to the shaft
    line, so ``D = |E_rcm|^2`` is the squared distance that Marinho, Adorno,
    Harada and Mitsuishi ("Dynamic active constraints for surgical robots
    using vector field inequalities", IEEE T-RO 35(5), 2019) constrain, with
    the Jacobian ``J_D = 2 E_rcm^T J_rcm`` (``dD/dt = J_D qdot``, (4)).  Their
    inequality for a safe zone ``D <= r^2``,

        dD/dt <= -eta (D - r^2),

    lets D approach r^2 no faster than exponentially with rate eta and pulls
    it back at that rate from outside; divided by 2r, so that the row is in
    m/s and of unit scale at the boundary (the same set of qdot):
    ``row = E_rcm^T J_rcm / r``, ``rate = eta (r^2 - D) / (2 r)``.
    ``E_rcm`` (3), ``J_rcm`` (3 x nq), ``radius`` r (m) and ``eta`` (1/s): SX.
    """
    D = ca.sumsqr(E_rcm)
    return E_rcm.T @ J_rcm / radius, eta * (radius**2 - D) / (2 * radius)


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
