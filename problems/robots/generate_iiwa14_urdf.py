"""Generate ``iiwa14_tool.urdf``: the KUKA LBR iiwa 14 R820 with a straight surgical tool.

The LBR iiwa 14 R820 has the geometry of the LBR Med 14 used in surgery.
This script is the provenance of the committed URDF (``docs/robots.md``);
run it from anywhere::

    python problems/robots/generate_iiwa14_urdf.py

Sources, one per table below (nothing is downloaded at run time):

- KUKA LBR iiwa 14 R820 data sheet: link lengths 0.36 / 0.42 / 0.40 /
  0.126 m (base to joint 2, joint 2 to 4, 4 to 6, 6 to the flange) and ranges
  of motion +-170/120/170/120/170/120/175 deg; the same ranges are the joint
  limits of Drake's and IFL-CAMP iiwa_stack's descriptions (below).
- KUKA brochure "Sensitive robotics_LBR iiwa", p. 30, axis data of the
  LBR iiwa 14 R820: maximum velocities 85/85/100/75/130/135/135 deg/s and
  maximum torques 320/320/176/176/110/40/40 Nm, as transcribed in Drake's
  ``manipulation/models/iiwa_description/README.md`` (RobotLocomotion/drake,
  commit 007f5fc9322b48985b40574638e0e6b5697668f7), which cites that page.
- Joint placements (how each of those lengths splits between the two link
  frames around a roll joint) and dynamics: Drake's maintained description
  ``manipulation/models/iiwa_description/urdf/iiwa14_no_collision.urdf``, same
  commit.  Its link frames are those of KUKA's meshes (and of IFL-CAMP
  ``iiwa_stack``); its masses (5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2 kg for
  links 1-7, 5 kg for the base) add up to 30.6 kg, the data sheet's 29.9 kg
  within 3 %.  It was chosen over IFL-CAMP ``iiwa_stack``'s ``iiwa14.xacro``,
  whose inertial values are the LWR4+'s (17.5 kg for links 1-7), and over
  Stürz et al., "Parameter identification of the KUKA LBR iiwa robot including
  constraints on physical feasibility" (IFAC 2017), whose tables we could not
  check against a primary copy here.  Inertias are diagonal about the centre
  of mass in the link frames, so no frame conversion is needed.

The tool is the benchmark's standard shaft (:data:`qpbench.problems.robots.urdf.SURGICAL_TOOL`)
on the flange, along the flange z axis, which is joint 7's axis; the
``wrist`` frame is the origin of link 6, where the axes of joints 6 and 7
meet, so wrist, flange and tool tip are collinear and joint 7 rolls about
the shaft.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qpbench.problems.robots.urdf import (
    Cylinder,
    Inertial,
    Joint,
    Limits,
    Link,
    Mount,
    save,
    write_arm_urdf,
)

PI = np.pi
#: Joint origins (xyz m, rpy rad) of Drake's iiwa14_no_collision.urdf; every axis is the child
#: frame's +z.
JOINT_ORIGINS = [
    ((0.0, 0.0, 0.1575), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.2025), (PI / 2, 0.0, PI)),
    ((0.0, 0.2045, 0.0), (PI / 2, 0.0, PI)),
    ((0.0, 0.0, 0.2155), (PI / 2, 0.0, 0.0)),
    ((0.0, 0.1845, 0.0), (-PI / 2, PI, 0.0)),
    ((0.0, 0.0, 0.2155), (PI / 2, 0.0, 0.0)),
    ((0.0, 0.081, 0.0), (-PI / 2, PI, 0.0)),
]
#: Flange on link 7 (Drake's ``iiwa_link_ee_kuka``, whose rpy (pi, pi, pi) is the identity).
FLANGE_XYZ = (0.0, 0.0, 0.045)
#: KUKA data sheet: range of motion (deg); brochure p. 30: maximum velocity (deg/s) and torque (Nm).
POSITION_LIMIT_DEG = [170, 120, 170, 120, 170, 120, 175]
VELOCITY_LIMIT_DEG = [85, 85, 100, 75, 130, 135, 135]
EFFORT_NM = [320, 320, 176, 176, 110, 40, 40]
#: Drake iiwa14_no_collision.urdf: mass (kg), centre of mass (m) and principal moments Ixx, Iyy, Izz
#: (kg m^2) about it, in the link frame; index 0 is the base (iiwa_link_0).
MASS = [5.0, 5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2]
COM = [
    [-0.1, 0.0, 0.07],
    [0.0, -0.03, 0.12],
    [0.0003, 0.059, 0.042],
    [0.0, 0.03, 0.13],
    [0.0, 0.067, 0.034],
    [0.0001, 0.021, 0.076],
    [0.0, 0.0006, 0.0004],
    [0.0, 0.0, 0.02],
]
INERTIA = [
    [0.05, 0.06, 0.03],
    [0.033, 0.0333, 0.0123],
    [0.0305, 0.0304, 0.011],
    [0.025, 0.0238, 0.0076],
    [0.017, 0.0164, 0.006],
    [0.01, 0.0087, 0.00449],
    [0.0049, 0.0047, 0.0036],
    [0.001, 0.001, 0.001],
]
#: Radius (m) of the visual cylinders (cosmetic only).
LINK_RADIUS = 0.06


def link(i: int) -> Link:
    """Link ``i`` (0 is the base) with its inertial and a visual cylinder towards the next joint."""
    end = JOINT_ORIGINS[i][0] if i < 7 else FLANGE_XYZ
    return Link(
        f"iiwa_link_{i}",
        Inertial.diagonal(MASS[i], COM[i], INERTIA[i]),
        Cylinder.between((0, 0, 0), end, LINK_RADIUS),
    )


def joint(i: int) -> Joint:
    """Joint ``i + 1`` (``i`` 0-based) with the data sheet's limits."""
    lo, qd = np.deg2rad(POSITION_LIMIT_DEG[i]), np.deg2rad(VELOCITY_LIMIT_DEG[i])
    xyz, rpy = JOINT_ORIGINS[i]
    return Joint(
        f"iiwa_joint_{i + 1}",
        f"iiwa_link_{i}",
        f"iiwa_link_{i + 1}",
        xyz,
        rpy,
        axis=(0, 0, 1),
        limits=Limits(-lo, lo, qd, EFFORT_NM[i]),
    )


def generate() -> str:
    """The URDF text."""
    chain = [(joint(i), link(i + 1)) for i in range(7)]
    return write_arm_urdf(
        "iiwa14_tool",
        "generate_iiwa14_urdf.py",
        link(0),
        chain,
        wrist=Mount("iiwa_link_6"),
        flange=Mount("iiwa_link_7", FLANGE_XYZ),
    )


def main() -> None:
    save(Path(__file__).with_name("iiwa14_tool.urdf"), generate())


if __name__ == "__main__":
    main()
