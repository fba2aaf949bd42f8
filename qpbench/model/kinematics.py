"""Symbolic kinematics of the robot and tool, built once with CasADi.

The graph is built from the joint placements and axes *as Pinocchio parses
them* from the robot's URDF, so no DH table is copied into code.  Everything
problem (22) needs at a state is one call of one compiled ``casadi.Function``.

Symbols follow the paper (Hu et al.): ``tip`` is r_m = f1(q) of (3),
``E_rcm`` is (2), ``J_T`` and ``J_rcm`` are the Jacobians of (4),
``h_i = dJ_T/dq_i`` is (14), ``JdH`` is J_T◇h of (18) and ``mu`` is (5).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

#: Names of the outputs of :attr:`Kinematics.function`, in order.
OUTPUTS = ("tip", "wrist", "E_rcm", "J_T", "J_rcm", "JdH", "mu", "N")


@dataclass(frozen=True)
class Kinematics:
    """CasADi kinematics of a serial arm with a straight tool.

    Attributes
    ----------
    function : casadi.Function
        ``(q[7], r_rcm[3]) -> tip, wrist, E_rcm, J_T, J_rcm, JdH, mu, N``
        (see :func:`build_kinematics`).
    d : float
        Constant distance ``|r_m - r_{m-1}|`` from the wrist to the tool tip (m).
    nq : int
        Number of joints.
    """

    function: ca.Function
    d: float
    nq: int

    def __call__(self, q: np.ndarray, r_rcm: np.ndarray) -> dict[str, Any]:
        """Evaluate every output at ``q`` for the trocar ``r_rcm`` (arrays, ``mu`` a float)."""
        values = self.function(np.asarray(q, float), np.asarray(r_rcm, float))
        out: dict[str, Any] = {name: np.array(v) for name, v in zip(OUTPUTS, values)}
        for name in ("tip", "wrist", "E_rcm"):
            out[name] = out[name].ravel()
        out["mu"] = float(out["mu"][0, 0])
        return out


def rcm_cross(r_rcm: Any, wrist: Any, tip: Any, xp: ModuleType = ca) -> Any:
    """``(r_rcm - r_{m-1}) x (r_m - r_{m-1})``: d times the RCM error E_rcm of (2).

    ``xp`` is ``casadi`` (3-vectors, symbols: the compiled graph divides by d)
    or ``numpy`` (arrays of points along their last axis: the harness's
    metric ``|E_rcm| = |rcm_cross| / d`` on the plant's measured wrist and
    tip), one formula for both.
    """
    return xp.cross(r_rcm - wrist, tip - wrist)


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _axis_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues' formula: rotation by ``angle`` about the unit ``axis``."""
    K = ca.DM(_skew(axis))
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def joint_axes(model: pin.Model) -> list[np.ndarray]:
    """Unit rotation axis of each revolute joint, read from Pinocchio's motion subspace."""
    axes = []
    for joint in model.joints[1:]:
        if joint.nq != 1:
            raise ValueError(f"joint {joint.shortname()} is not a 1-DoF revolute joint")
        data = joint.createData()
        joint.calc(data, np.zeros(model.nq))
        S = np.array(data.S).ravel()
        if np.linalg.norm(S[:3]) > 1e-12:
            raise ValueError(
                f"joint {joint.shortname()} is prismatic; only revolute joints are supported"
            )
        axes.append(S[3:] / np.linalg.norm(S[3:]))
    return axes


def frame_pose(
    model: pin.Model, joint_poses: list[tuple[ca.SX, ca.SX]], name: str
) -> tuple[ca.SX, ca.SX]:
    """Rotation and position (base frame) of the named Pinocchio frame."""
    if not model.existFrame(name):
        raise ValueError(f"robot model has no frame named {name!r}")
    frame = model.frames[model.getFrameId(name)]
    R_j, p_j = joint_poses[frame.parentJoint]
    return R_j @ ca.DM(frame.placement.rotation), p_j + R_j @ ca.DM(frame.placement.translation)


def forward_kinematics(model: pin.Model, q: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
    """Symbolic pose (R, p) of every joint frame, index 0 being the universe."""
    poses: list[tuple[ca.SX, ca.SX]] = [(ca.SX.eye(3), ca.SX.zeros(3))]
    for i, axis in enumerate(joint_axes(model), start=1):
        R_parent, p_parent = poses[model.parents[i]]
        placement = model.jointPlacements[i]
        R = R_parent @ ca.DM(placement.rotation) @ _axis_rotation(axis, q[model.joints[i].idx_q])
        p = p_parent + R_parent @ ca.DM(placement.translation)
        poses.append((R, p))
    return poses


def build_kinematics(
    urdf: Path, wrist: str = "wrist", tip: str = "tool_tip", flange: str = "flange"
) -> Kinematics:
    """Build the kinematics of problem (22) from a URDF.

    Outputs of the returned function, at ``(q, r_rcm)``:

    - ``tip``: tool-tip position r_m = f1(q), (3);
    - ``wrist``: the shaft point r_{m-1} behind the trocar;
    - ``E_rcm``: RCM error (2), ``(r_rcm - r_{m-1}) x (r_m - r_{m-1}) / d``;
    - ``J_T = d tip / dq`` and ``J_rcm = d E_rcm / dq``, (4);
    - ``JdH``: J_T◇h of (18), row i = vec(J_T h_i^T)^T with h_i = dJ_T/dq_i (14),
      so that ``JdH @ vec((J_T J_T^T)^-1)`` is the gradient of log mu (17);
    - ``mu = sqrt(det(J_T J_T^T))``, (5);
    - ``N``: 3x2 orthonormal basis of the plane normal to the shaft (flange x, y axes).

    ``vec`` is column-major throughout, so ``vec(A B) = (I kron A) vec(B)``.
    """
    model = pin.buildModelFromUrdf(str(urdf))
    q = ca.SX.sym("q", model.nq)
    r_rcm = ca.SX.sym("r_rcm", 3)
    poses = forward_kinematics(model, q)
    _, p_tip = frame_pose(model, poses, tip)
    _, p_wrist = frame_pose(model, poses, wrist)
    R_flange, _ = frame_pose(model, poses, flange)

    d = float(ca.evalf(ca.substitute(ca.norm_2(p_tip - p_wrist), q, ca.DM.zeros(model.nq))))
    E_rcm = rcm_cross(r_rcm, p_wrist, p_tip) / d  # (2)
    J_T = ca.jacobian(p_tip, q)
    J_rcm = ca.jacobian(E_rcm, q)
    dJ_dq = ca.jacobian(ca.vec(J_T), q)  # column i is vec(h_i), (14)
    h = [ca.reshape(dJ_dq[:, i], 3, model.nq) for i in range(model.nq)]
    JdH = ca.vertcat(*[ca.vec(J_T @ h_i.T).T for h_i in h])
    mu = ca.sqrt(ca.det(J_T @ J_T.T))
    N = R_flange[:, 0:2]
    function = ca.Function(
        "kinematics",
        [q, r_rcm],
        [p_tip, p_wrist, E_rcm, J_T, J_rcm, JdH, mu, N],
        ["q", "r_rcm"],
        list(OUTPUTS),
    )
    return Kinematics(function=function, d=d, nq=model.nq)


def grad_log_manipulability(J: np.ndarray, JdH: np.ndarray) -> np.ndarray:
    """``grad_q log mu = (J_T◇h) vec((J_T J_T^T)^-1)``, (17)-(18) (vec column-major), in numpy."""
    return JdH @ np.linalg.inv(J @ J.T).ravel(order="F")
