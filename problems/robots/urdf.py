"""Write the URDF of a serial revolute arm holding a straight tool.

Every robot of qpbench is one URDF, written by a generator script in
``problems/robots/`` from published parameter tables, and read by CasADi
(through Pinocchio's parsed joint placements), Pinocchio and MuJoCo alike
(``docs/robots.md``).  This module is what those generators share:

- :class:`Inertial`, :class:`Cylinder`, :class:`Link`, :class:`Limits` and
  :class:`Joint` describe the chain, :class:`Mount` the fixed frames and
  :class:`Tool` the straight tool;
- :meth:`Inertial.re_expressed` converts a centre of mass and inertia given
  in another frame (a DH frame, a maker's CAD frame) into the URDF link frame;
- :func:`standard_dh_frames` and :func:`modified_dh_origin` turn DH tables
  into those frames and into URDF joint origins;
- :func:`write_arm_urdf` writes the document, :func:`save` the file.

The document always holds what the rest of qpbench relies on:

- ``<mujoco><compiler fusestatic="false"/></mujoco>``, so that MuJoCo keeps
  the fixed links as bodies (the plant reads the ``wrist`` and ``tool_tip``
  bodies) and does not rebalance inertias;
- the fixed links ``wrist`` (a point on the roll axis of the last joint: the
  paper's r_{m-1}, on the shaft behind the trocar), ``flange``, ``tool`` (the
  shaft, along the flange z axis) and ``tool_tip`` (r_m, ``Tool.length``
  along the flange z axis);
- inertias that satisfy the triangle inequality, which MuJoCo requires
  (:func:`check_inertia` raises naming the link otherwise).

Numbers are written with ten significant digits (limits with twelve, joint
rotations with thirteen) after rounding to 12 decimals, which drops the 1e-17
residue of frame rotations, so that a generator's output is reproducible
byte for byte.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qpbench.common.files import write_atomic

#: ``balanceinertia="false"``: MuJoCo must read the inertias as written (and reject bad ones).
MUJOCO_TAG = (
    "  <mujoco>\n"
    '    <compiler fusestatic="false" discardvisual="false" balanceinertia="false"/>\n'
    "  </mujoco>\n"
)
#: Names of the fixed frames of every arm (the defaults of a robot data file's ``[frames]``).
WRIST, FLANGE, TOOL, TIP = "wrist", "flange", "tool", "tool_tip"
#: Relative tolerance of the triangle inequality (MuJoCo's own check is exact).
_TRIANGLE_TOL = 1e-12


def clean(value: float) -> float:
    """``value`` rounded to 12 decimals.

    Drops the 1e-17 residue of rotations, and negative zeros.
    """
    return float(np.round(value, 12)) + 0.0


def fmt(values: Sequence[float] | np.ndarray, digits: int = 10) -> str:
    """Space-separated numbers, each :func:`clean` and with ``digits`` significant digits."""
    return " ".join(f"{clean(v):.{digits}g}" for v in np.asarray(values, dtype=float).ravel())


def rotation_rpy(rpy: Sequence[float]) -> np.ndarray:
    """URDF rotation of roll, pitch, yaw (fixed axes x, y, z): ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ Ry @ Rx


def pose(xyz: Sequence[float], rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Homogeneous transform (4x4) of a URDF ``<origin xyz rpy>``."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation_rpy(rpy), xyz
    return T


def standard_dh_frames(
    d: Sequence[float], a: Sequence[float], alpha: Sequence[float]
) -> list[np.ndarray]:
    """Standard-DH frames 1..n at q = 0, in the base frame (4x4 each).

    ``T_i = T_{i-1} Rz(0) Tz(d_i) Tx(a_i) Rx(alpha_i)`` (Spong's convention:
    frame i sits at the distal end of link i, on the axis of joint i + 1).
    """
    frames, T = [], np.eye(4)
    for d_i, a_i, alpha_i in zip(d, a, alpha):
        ca, sa = np.cos(alpha_i), np.sin(alpha_i)
        step = np.array([[1, 0, 0, a_i], [0, ca, -sa, 0], [0, sa, ca, d_i], [0, 0, 0, 1.0]])
        T = T @ step
        frames.append(T.copy())
    return frames


def modified_dh_origin(a: float, alpha: float, d: float) -> tuple[list[float], list[float]]:
    """URDF joint origin ``(xyz, rpy)`` of one row of a modified (Craig) DH table, axis +z.

    ``T_{i-1,i} = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i) Tz(d_i)``; as Rz and Tz
    commute this is the fixed origin ``Tx(a) Rx(alpha) Tz(d)`` followed by the
    joint's rotation about its own z axis, so the URDF link frame is the DH frame.
    """
    return [a, -np.sin(alpha) * d, np.cos(alpha) * d], [alpha, 0.0, 0.0]


@dataclass(frozen=True)
class Inertial:
    """Mass (kg), centre of mass (m) and inertia about it (kg m^2), in the axes of one frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @classmethod
    def of(
        cls,
        mass: float,
        com: Sequence[float],
        ixx: float,
        ixy: float,
        ixz: float,
        iyy: float,
        iyz: float,
        izz: float,
    ) -> Inertial:
        """An inertial from the six components of its inertia about the centre of mass."""
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)
        return cls(float(mass), np.asarray(com, dtype=float), inertia)

    @classmethod
    def diagonal(cls, mass: float, com: Sequence[float], moments: Sequence[float]) -> Inertial:
        """An inertial whose principal axes are those of its frame."""
        return cls(
            float(mass), np.asarray(com, dtype=float), np.diag(np.asarray(moments, dtype=float))
        )

    def re_expressed(self, T_source: np.ndarray, T_link: np.ndarray) -> Inertial:
        """This inertial, given in the frame ``T_source``, expressed in the frame ``T_link``.

        Both frames are rigidly attached to the same body and given as poses
        (4x4) in a common frame, typically the base at q = 0:
        ``com_L = R_L^T (p_S + R_S com_S - p_L)`` and ``I_L = R I_S R^T`` with
        ``R = R_L^T R_S`` (the inertia is about the centre of mass in both).
        """
        R_L = T_link[:3, :3]
        R = R_L.T @ T_source[:3, :3]
        com = R_L.T @ (T_source[:3, 3] + T_source[:3, :3] @ self.com - T_link[:3, 3])
        return Inertial(self.mass, com, R @ self.inertia @ R.T)


#: A frame-only link: Pinocchio and MuJoCo both accept a tiny inertial, which keeps the frame a body
#: in MuJoCo.
MASSLESS = Inertial.diagonal(1e-6, (0.0, 0.0, 0.0), (1e-9, 1e-9, 1e-9))


@dataclass(frozen=True)
class Cylinder:
    """A visual cylinder (m) along the z axis of its origin ``xyz`` (``rpy`` omitted when None)."""

    radius: float
    length: float
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] | None = None

    @classmethod
    def between(cls, start: Sequence[float], end: Sequence[float], radius: float) -> Cylinder:
        """The cylinder from point ``start`` to point ``end`` of its link frame."""
        start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        u = end - start
        length = float(np.linalg.norm(u))
        pitch = float(np.arccos(np.clip(u[2] / length, -1.0, 1.0))) if length > 0 else 0.0
        yaw = float(np.arctan2(u[1], u[0])) if np.hypot(u[0], u[1]) > 1e-12 else 0.0
        return cls(radius, length, tuple((start + end) / 2), (0.0, pitch, yaw))


@dataclass(frozen=True)
class Link:
    """A URDF link: its name, inertial (in the link frame) and optional visual."""

    name: str
    inertial: Inertial
    visual: Cylinder | None = None


@dataclass(frozen=True)
class Limits:
    """Joint position (rad), velocity (rad/s) and effort (Nm) limits of a revolute joint."""

    lower: float
    upper: float
    velocity: float
    effort: float


@dataclass(frozen=True)
class Joint:
    """A URDF joint into ``child``: revolute about ``axis`` with ``limits``, or fixed.

    ``axis`` is in the child frame.

    ``xyz`` and ``rpy`` place the child frame in the parent frame at q = 0.
    """

    name: str
    parent: str
    child: str
    xyz: Sequence[float] = (0.0, 0.0, 0.0)
    rpy: Sequence[float] = (0.0, 0.0, 0.0)
    axis: Sequence[float] | None = None
    limits: Limits | None = None

    def __post_init__(self) -> None:
        if (self.axis is None) != (self.limits is None):
            raise ValueError(
                f"joint {self.name}: a revolute joint needs both an axis and limits, a fixed one "
                "neither"
            )

    @property
    def revolute(self) -> bool:
        """Whether the joint turns (a fixed joint is one locked at q = 0)."""
        return self.axis is not None


@dataclass(frozen=True)
class Mount:
    """Where a fixed frame sits: on link ``parent`` at ``xyz``, ``rpy``."""

    parent: str
    xyz: Sequence[float] = (0.0, 0.0, 0.0)
    rpy: Sequence[float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Tool:
    """A straight tool shaft (a solid cylinder, m and kg) along the flange z axis."""

    length: float
    mass: float
    radius: float

    def link(self) -> Link:
        """The ``tool`` link: the shaft's inertial and visual, from the flange to the tip."""
        L, r = self.length, self.radius
        inertial = Inertial.diagonal(
            self.mass,
            (0.0, 0.0, L / 2),
            self.mass * np.array([L**2 / 12 + r**2 / 4] * 2 + [r**2 / 2]),
        )
        return Link(TOOL, inertial, Cylinder(r, L, (0.0, 0.0, L / 2)))


#: The benchmark's surgical tool: 0.35 m of 8 mm shaft, 0.2 kg (the LWR4+ scenarios' tool).
SURGICAL_TOOL = Tool(length=0.35, mass=0.2, radius=0.004)


def principal_moments(inertia: np.ndarray) -> np.ndarray:
    """Eigenvalues of a symmetric inertia tensor, ascending."""
    return np.linalg.eigvalsh(np.asarray(inertia, dtype=float))


def check_inertia(name: str, inertial: Inertial) -> None:
    """Raise ``ValueError`` naming link ``name`` unless its inertial is physical.

    Mass positive, inertia symmetric with positive principal moments A <= B <= C
    satisfying the triangle inequality A + B >= C, which MuJoCo checks when it
    compiles the model (with ``balanceinertia="false"``).
    """
    I = inertial.inertia
    if not inertial.mass > 0:
        raise ValueError(f"link {name}: mass must be positive, got {inertial.mass}")
    if not np.allclose(I, I.T, rtol=0, atol=1e-15):
        raise ValueError(f"link {name}: inertia is not symmetric")
    A, B, C = principal_moments(I)
    if A <= 0 or A + B < C * (1 - _TRIANGLE_TOL):
        raise ValueError(
            f"link {name}: principal moments {A:.4g}, {B:.4g}, {C:.4g} break A + B >= C > 0"
        )


def _inertial_xml(inertial: Inertial) -> str:
    I = inertial.inertia
    return (
        f'    <inertial>\n      <origin xyz="{fmt(inertial.com)}" rpy="0 0 0"/>\n      <mass '
        f'value="{inertial.mass:.10g}"/>\n      <inertia ixx="{clean(I[0, 0]):.10g}" '
        f'ixy="{clean(I[0, 1]):.10g}" ixz="{clean(I[0, 2]):.10g}" iyy="{clean(I[1, 1]):.10g}" '
        f'iyz="{clean(I[1, 2]):.10g}" izz="{clean(I[2, 2]):.10g}"/>\n    </inertial>\n'
    )


def _visual_xml(visual: Cylinder) -> str:
    rpy = "" if visual.rpy is None else f' rpy="{fmt(visual.rpy, 6)}"'
    return (
        f'    <visual>\n      <origin xyz="{fmt(visual.xyz, 6)}"{rpy}/>\n'
        f'      <geometry><cylinder radius="{visual.radius:.6g}" '
        f'length="{visual.length:.6g}"/></geometry>\n'
        "    </visual>\n"
    )


def link_xml(link: Link) -> str:
    """The ``<link>`` element of ``link``, after :func:`check_inertia`."""
    check_inertia(link.name, link.inertial)
    visual = "" if link.visual is None else _visual_xml(link.visual)
    return f'  <link name="{link.name}">\n{_inertial_xml(link.inertial)}{visual}  </link>\n'


def joint_xml(joint: Joint) -> str:
    """The ``<joint>`` element of ``joint``."""
    kind = "revolute" if joint.revolute else "fixed"
    parts = [
        f'  <joint name="{joint.name}" type="{kind}">\n    <parent link="{joint.parent}"/>\n',
        f'    <child link="{joint.child}"/>\n    <origin xyz="{fmt(joint.xyz)}" '
        f'rpy="{fmt(joint.rpy, 13)}"/>\n',
    ]
    if joint.revolute:
        lim = joint.limits
        parts.append(f'    <axis xyz="{fmt(joint.axis)}"/>\n')
        parts.append(
            f'    <limit lower="{lim.lower:.12g}" upper="{lim.upper:.12g}" '
            f'velocity="{lim.velocity:.12g}" effort="{lim.effort:.10g}"/>\n'
        )
    parts.append("  </joint>\n")
    return "".join(parts)


def write_arm_urdf(
    name: str,
    generator: str,
    base: Link,
    chain: Sequence[tuple[Joint, Link]],
    wrist: Mount,
    flange: Mount,
    tool: Tool = SURGICAL_TOOL,
) -> str:
    """The URDF document of a serial arm with a straight tool.

    Parameters
    ----------
    name
        ``<robot name>``.
    generator
        File name of the generating script, written into the header comment.
    base
        The root link (welded to the world: its inertial has no effect on M(q)).
    chain
        ``(joint, link)`` pairs from the base outwards, each joint's parent
        being the previous link; fixed joints are allowed (a locked joint).
    wrist, flange
        Where the fixed ``wrist`` and ``flange`` frames sit.  The flange z axis
        is the tool's axis; the wrist must lie on it (on the roll axis of the
        last joint) for the paper's d = |r_m - r_{m-1}| to be constant.
    tool
        The shaft: link ``tool`` on the flange, frame ``tool_tip`` at
        ``tool.length`` along the flange z axis.
    """
    parent = base.name
    for joint, link in chain:
        if joint.parent != parent or joint.child != link.name:
            raise ValueError(
                f"joint {joint.name} must join {parent} to {link.name}, got {joint.parent} -> "
                f"{joint.child}"
            )
        parent = link.name
    parts = [
        '<?xml version="1.0"?>\n',
        f"<!-- Generated by {generator}: do not edit by hand. -->\n",
        f'<robot name="{name}">\n',
        MUJOCO_TAG,
        link_xml(base),
    ]
    for joint, link in chain:
        parts += [joint_xml(joint), link_xml(link)]
    for frame, mount in ((WRIST, wrist), (FLANGE, flange)):
        parts += [
            joint_xml(Joint(f"{frame}_joint", mount.parent, frame, mount.xyz, mount.rpy)),
            link_xml(Link(frame, MASSLESS)),
        ]
    parts += [joint_xml(Joint(f"{TOOL}_joint", FLANGE, TOOL)), link_xml(tool.link())]
    parts += [
        joint_xml(Joint(f"{TIP}_joint", TOOL, TIP, (0.0, 0.0, tool.length))),
        link_xml(Link(TIP, MASSLESS)),
    ]
    parts.append("</robot>\n")
    return "".join(parts)


def save(path: Path, text: str) -> None:
    """Write a generated URDF to ``path`` atomically and say so on stdout."""
    write_atomic(path, text)
    print(f"wrote {path}")
