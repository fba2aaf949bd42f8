"""Generate ``lwr4_tool.urdf``: the KUKA LWR4+ with a straight surgical tool.

This script is the provenance of the committed URDF, which is the single
robot model read by CasADi (through Pinocchio's parsed joint placements),
Pinocchio and MuJoCo.  Run it from anywhere::

    python problems/robots/generate_lwr4_urdf.py            # all three files
    python problems/robots/generate_lwr4_urdf.py --joints 6 # one of them

Kinematics follow the CentroEPiaggio ``kuka-lwr`` description
(``lwr_description/model/kuka_lwr.urdf.xacro``; the same numbers are in the
epfl-lasa and kuka-isir descriptions): every joint origin is a pure offset
along the previous link's z axis, axes ``+z, -y, +z, +y, +z, -y, +z``, all
URDF link frames aligned with the base at q = 0.  Masses, centres of mass
and inertias are those of Gaz, Flacco and De Luca (ICRA 2014), as given in
the Robotics Toolbox for MATLAB ``mdl_LWR.m``, in standard DH frames; they
are re-expressed in the URDF link frames through the constant transform, at
q = 0, between the DH frame of link i and URDF link i (both rigidly attached
to link i).

``--joints 6`` and ``--joints 8`` write two test arms into ``tests/data/``
(``docs/robots.md``): the LWR4+ with joint 7 locked at 0 (6 joints), and the
LWR4+ on an extra revolute base joint, vertical, 0.1 m beside joint 1 (8 joints).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from qpbench.problems.robots.urdf import (
    Cylinder,
    Inertial,
    Joint,
    Limits,
    Link,
    Mount,
    pose,
    save,
    standard_dh_frames,
    write_arm_urdf,
)

JOINT_OFFSETS_Z = [0.11, 0.2005, 0.20, 0.20, 0.20, 0.19, 0.078]
JOINT_AXES = [(0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1)]
POSITION_LIMIT_DEG = [170, 120, 170, 120, 170, 120, 170]
VELOCITY_LIMIT_DEG = [110, 110, 128, 128, 204, 184, 184]
EFFORT_NM = [176, 176, 100, 100, 100, 38, 38]

DH_D = [0.3105, 0.0, 0.40, 0.0, 0.39, 0.0, 0.078]
DH_ALPHA = [np.pi / 2, -np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, 0.0]
MASS = [4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3]
COM_DH = [
    [0.0, -0.03, 0.12],
    [0.0003, 0.059, 0.042],
    [0.0, 0.03, 0.13],
    [0.0, 0.007, 0.034],
    [0.0001, 0.021, 0.076],
    [0.0, 0.0006, 0.0004],
    [0.0, 0.0, 0.02],
]
INERTIA_DH = [
    [0.0038166, 0.0038166, 0.0036],
    [0.05, 0.018, 0.044],
    [0.08, 0.075, 0.01],
    [0.03, 0.01, 0.029],
    [0.02, 0.018, 0.005],
    [0.005, 0.0036, 0.0047],
    [0.001, 0.001, 0.001],
]
#: The root link; welded to the world, so its (nominal) inertial has no effect on the dynamics.
BASE = Link("base", Inertial.diagonal(2.0, (0.0, 0.0, 0.05), (0.01, 0.01, 0.01)))
#: The 8-joint test arm: the LWR4+ base on a nominal turntable (not a KUKA part), turning about a
#: vertical axis 0.1 m beside joint 1's, with joint 1's limits.
PEDESTAL = Link("pedestal", Inertial.diagonal(5.0, (0.0, 0.0, 0.05), (0.05, 0.05, 0.05)))
BASE_JOINT = Joint(
    "base_joint",
    "pedestal",
    "base",
    (0.1, 0.0, 0.05),
    axis=(0, 0, 1),
    limits=Limits(-np.deg2rad(170), np.deg2rad(170), np.deg2rad(110), 176),
)
#: Where each variant is written, relative to the repository root.
OUTPUTS = {
    7: "problems/robots/lwr4_tool.urdf",
    6: "tests/data/lwr4_6dof_tool.urdf",
    8: "tests/data/lwr4_8dof_tool.urdf",
}


def urdf_link_frames_at_zero() -> list[np.ndarray]:
    """Poses of URDF link frames 1..7 at q = 0 (all aligned with the base)."""
    return [pose((0.0, 0.0, z)) for z in np.cumsum(JOINT_OFFSETS_Z)]


def link(i: int) -> Link:
    """URDF link ``i`` (0-based): the DH-frame inertial of Gaz et al. and a visual.

    The inertial is re-expressed in the link's frame.
    """
    T_dh = standard_dh_frames(DH_D, [0.0] * 7, DH_ALPHA)[i]
    inertial = Inertial.diagonal(MASS[i], COM_DH[i], INERTIA_DH[i]).re_expressed(
        T_dh, urdf_link_frames_at_zero()[i]
    )
    length = JOINT_OFFSETS_Z[i + 1] if i < 6 else 0.02
    z = JOINT_OFFSETS_Z[i + 1] / 2 if i < 6 else 0.0
    return Link(f"lwr_link_{i + 1}", inertial, Cylinder(0.06, length, (0.0, 0.0, z)))


def joint(i: int) -> Joint:
    """URDF joint ``i`` (0-based) with the LWR4+'s limits."""
    lo, hi = np.deg2rad(POSITION_LIMIT_DEG[i]), np.deg2rad(VELOCITY_LIMIT_DEG[i])
    parent = "base" if i == 0 else f"lwr_link_{i}"
    return Joint(
        f"lwr_joint_{i + 1}",
        parent,
        f"lwr_link_{i + 1}",
        (0.0, 0.0, JOINT_OFFSETS_Z[i]),
        axis=JOINT_AXES[i],
        limits=Limits(-lo, lo, hi, EFFORT_NM[i]),
    )


def generate(joints: int = 7) -> str:
    """The URDF text: the LWR4+ (7 joints), or a test arm with 6 or 8 joints."""
    if joints not in OUTPUTS:
        raise ValueError(f"joints must be one of {sorted(OUTPUTS)}, got {joints}")
    chain = [(joint(i), link(i)) for i in range(7)]
    if joints == 6:
        chain[6] = (replace(chain[6][0], axis=None, limits=None), chain[6][1])
    base = BASE
    if joints == 8:
        base, chain = PEDESTAL, [(BASE_JOINT, BASE), *chain]
    name = "lwr4_tool" if joints == 7 else f"lwr4_{joints}dof_tool"
    return write_arm_urdf(
        name,
        "generate_lwr4_urdf.py",
        base,
        chain,
        wrist=Mount("lwr_link_6"),
        flange=Mount("lwr_link_7"),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--joints", type=int, choices=sorted(OUTPUTS), help="write only this variant"
    )
    args = parser.parse_args()
    root = Path(__file__).resolve().parents[2]
    for joints in [args.joints] if args.joints else sorted(OUTPUTS):
        save(root / OUTPUTS[joints], generate(joints))


if __name__ == "__main__":
    main()
