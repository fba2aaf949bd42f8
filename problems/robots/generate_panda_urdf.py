"""Generate ``panda_tool.urdf``: the Franka Emika Panda with a straight surgical tool.

This script is the provenance of the committed URDF (``docs/robots.md``);
run it from anywhere::

    python problems/robots/generate_panda_urdf.py

Sources, one per table below (nothing is downloaded at run time):

- Geometry: Franka's modified (Craig) Denavit-Hartenberg table, "Robot and
  interface specifications" of the FCI documentation,
  ``source/control_parameters.rst`` of frankarobotics/docs (commit
  a76efff7cbe642f4bb5ec03436277907bde37cab; the same numbers in
  ``source/dh-parameters.csv`` of frankaemika/docs, commit
  2a134dd3315d900a4b79b515f11f5727113bd0cc).
- Limits: "Limits for Panda" of the same page, the table
  ``source/control-parameters-joint-fer.csv`` of frankarobotics/docs (commit
  539bf7f2c6ef12baf2a61251ee0d47386cdab32b): q_min, q_max (rad), qdot_max
  (rad/s), tau_j,max (Nm); its qddot_max (rad/s^2) is in ``panda.toml``.
- Dynamics: C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca,
  "Dynamic Identification of the Franka Emika Panda Robot With Retrieval of
  Feasible Parameters Using Penalty-Based Optimization", IEEE RA-L 4(4),
  2019, supplementary material, Tables VIII and IX (masses, centres of mass
  and inertias about them, in the modified-DH link frames), as transcribed by
  the authors in ``matlab/ConvertDynPars2VREP/DynPars2VREP.m`` of
  marcocognetti/FrankaEmikaPandaDynModel (commit
  04d453de704a14b47462dcb12f8573a0d0278876).  The z of link 1's centre of
  mass is 0 there: it is not identifiable (joint 1 is vertical, so it changes
  neither M(q) nor gravity).  Gaz et al. identify links 1 to 7 only; the
  base (link 0, welded to the world) gets a frame-only inertial.

URDF link i is the DH frame i (as in Franka's ``franka_description``):
joint i's origin is ``Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i)`` and it turns
about its own z axis, so Gaz's parameters need no frame conversion.  The
tool is the benchmark's standard shaft (:data:`qpbench.problems.robots.urdf.SURGICAL_TOOL`)
on the flange, along the flange z axis, which is joint 7's axis.  Joints 6
and 7 do not intersect (a_6 = 0.088 m); the ``wrist`` frame is the origin of
joint 7 (the foot on axis 7 of their common normal), on link 6, so wrist,
flange and tool tip are collinear and joint 7 rolls about the shaft.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qpbench.problems.robots.urdf import (
    MASSLESS,
    Cylinder,
    Inertial,
    Joint,
    Limits,
    Link,
    Mount,
    modified_dh_origin,
    save,
    write_arm_urdf,
)

PI = np.pi
#: Franka's modified DH table: a_{i-1} (m), alpha_{i-1} (rad), d_i (m) of joints 1-7, then the
#: flange.
DH_A = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088, 0.0]
DH_ALPHA = [0.0, -PI / 2, PI / 2, PI / 2, -PI / 2, PI / 2, PI / 2, 0.0]
DH_D = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0, 0.107]
#: "Limits for Panda" (control-parameters-joint-fer.csv): rad, rad/s, Nm.
Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
QD_MAX = [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100]
TAU_MAX = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
#: Gaz et al. 2019, Tables VIII-IX (DynPars2VREP.m): mass (kg) and centre of mass (m) of links 1-7
#: ...
MASS = [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 7.35522e-01]
COM = [
    [3.875e-03, 2.081e-03, 0.0],
    [-3.141e-03, -2.872e-02, 3.495e-03],
    [2.7518e-02, 3.9252e-02, -6.6502e-02],
    [-5.317e-02, 1.04419e-01, 2.7454e-02],
    [-1.1953e-02, 4.1065e-02, -3.8437e-02],
    [6.0149e-02, -1.4117e-02, -1.0517e-02],
    [1.0517e-02, -4.252e-03, 6.1597e-02],
]
#: ... and inertia about the centre of mass (kg m^2): Ixx, Ixy, Ixz, Iyy, Iyz, Izz.
INERTIA = [
    [7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03],
    [7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02],
    [3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02],
    [2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02],
    [3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03],
    [1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03],
    [1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03],
]
#: Radius (m) of the visual cylinders (cosmetic only).
LINK_RADIUS = 0.06


def origins() -> list[tuple[list[float], list[float]]]:
    """URDF origins ``(xyz, rpy)`` of joints 1-7 and of the flange, from the DH table."""
    return [modified_dh_origin(a, alpha, d) for a, alpha, d in zip(DH_A, DH_ALPHA, DH_D)]


def visual(i: int) -> Cylinder | None:
    """A cylinder from the origin of link ``i`` to the next joint (or flange).

    None where they coincide.
    """
    end = np.asarray(origins()[i][0])
    return Cylinder.between((0, 0, 0), end, LINK_RADIUS) if np.linalg.norm(end) > 1e-9 else None


def link(i: int) -> Link:
    """Link ``i`` (0 is the base) with its inertial of Gaz et al."""
    inertial = MASSLESS if i == 0 else Inertial.of(MASS[i - 1], COM[i - 1], *INERTIA[i - 1])
    return Link(f"panda_link{i}", inertial, visual(i))


def joint(i: int) -> Joint:
    """Joint ``i + 1`` (``i`` 0-based) with Franka's limits."""
    xyz, rpy = origins()[i]
    return Joint(
        f"panda_joint{i + 1}",
        f"panda_link{i}",
        f"panda_link{i + 1}",
        xyz,
        rpy,
        axis=(0, 0, 1),
        limits=Limits(Q_MIN[i], Q_MAX[i], QD_MAX[i], TAU_MAX[i]),
    )


def generate() -> str:
    """The URDF text."""
    chain = [(joint(i), link(i + 1)) for i in range(7)]
    wrist_xyz, _ = origins()[6]
    flange_xyz, flange_rpy = origins()[7]
    return write_arm_urdf(
        "panda_tool",
        "generate_panda_urdf.py",
        link(0),
        chain,
        wrist=Mount("panda_link6", wrist_xyz),
        flange=Mount("panda_link7", flange_xyz, flange_rpy),
    )


def main() -> None:
    save(Path(__file__).with_name("panda_tool.urdf"), generate())


if __name__ == "__main__":
    main()
