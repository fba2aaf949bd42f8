"""The shipped robots (LWR4+, iiwa 14, Panda) and the 6- and 8-joint test arms.

Each URDF is checked against its generator, its cited numbers and two
independent libraries: CasADi (qpbench.model.kinematics) = Pinocchio = MuJoCo for
the tip, the wrist, J_T, J_rcm and the flange axes, MuJoCo's M(q) =
Pinocchio's CRBA.  See ``docs/robots.md``.
"""

from __future__ import annotations

import importlib.util
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import qpbench
from qpbench.problems.robots.gains import impedance_gains, impedance_modes
from qpbench.model.kinematics import Kinematics, build_kinematics
from qpbench.model.paths import problems_dir
from qpbench.sim.plant import build_model, effort_limits
from qpbench.problems.robots.urdf import (
    Cylinder,
    Inertial,
    Joint,
    Limits,
    Link,
    Mount,
    check_inertia,
    principal_moments,
    rotation_rpy,
    write_arm_urdf,
)

ROBOTS = problems_dir() / "robots"
DATA = Path(__file__).resolve().parents[1] / "data"
#: name -> (URDF, generator script, generate() keyword arguments)
ARMS = {
    "lwr4": (ROBOTS / "lwr4_tool.urdf", "generate_lwr4_urdf.py", {}),
    "iiwa14": (ROBOTS / "iiwa14_tool.urdf", "generate_iiwa14_urdf.py", {}),
    "panda": (ROBOTS / "panda_tool.urdf", "generate_panda_urdf.py", {}),
    "lwr4_6dof": (DATA / "lwr4_6dof_tool.urdf", "generate_lwr4_urdf.py", {"joints": 6}),
    "lwr4_8dof": (DATA / "lwr4_8dof_tool.urdf", "generate_lwr4_urdf.py", {"joints": 8}),
}
SHIPPED = ("lwr4", "iiwa14", "panda")
#: The sinusoid scenario of each shipped robot.
SCENARIOS = {"lwr4": "sinusoid", "iiwa14": "iiwa14_sinusoid", "panda": "panda_sinusoid"}
#: A fixed trocar point for the E_rcm checks (any point will do for the formula of (2)).
R_RCM = np.array([0.5, 0.1, 0.4])

#: The makers' numbers, transcribed from the sources cited in the generators (not from their
#: tables). KUKA LWR4+ (kuka-lwr description): position (deg), velocity (deg/s), torque (Nm).
_LWR4 = (
    [170, 120, 170, 120, 170, 120, 170],
    [110, 110, 128, 128, 204, 184, 184],
    [176, 176, 100, 100, 100, 38, 38],
)
#: KUKA LBR iiwa 14 R820 data sheet and brochure p. 30: the same units.
_IIWA14 = (
    [170, 120, 170, 120, 170, 120, 175],
    [85, 85, 100, 75, 130, 135, 135],
    [320, 320, 176, 176, 110, 40, 40],
)
CITED_LIMITS = {  # name -> lower (rad), upper (rad), velocity (rad/s), torque (Nm)
    name: (-np.deg2rad(pos), np.deg2rad(pos), np.deg2rad(vel), np.array(tau, float))
    for name, (pos, vel, tau) in (("lwr4", _LWR4), ("iiwa14", _IIWA14))
}
CITED_LIMITS["panda"] = (  # Franka, "Limits for Panda" (control-parameters-joint-fer.csv)
    np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]),
    np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]),
    np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100]),
    np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]),
)
#: Hu et al., Table I: K_N2 (Nm/rad) and K_D2 (Nm s/rad), the LWR4+'s gains.
TABLE_I = {
    "kp": [80.0, 120.0, 60.0, 30.0, 20.0, 10.0, 10.0],
    "kd": [6.0, 10.0, 5.0, 3.0, 2.0, 1.0, 1.0],
}
#: Franka, "Limits for Panda": qddot_max (rad/s^2), the only acceleration limits a maker publishes
#: here.
PANDA_ACCELERATION = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]


@dataclass
class Arm:
    """One URDF read by the three libraries, with seeded configurations inside its limits."""

    name: str
    urdf: Path
    kin: Kinematics
    pmodel: pin.Model
    pdata: pin.Data
    mmodel: mujoco.MjModel
    mdata: mujoco.MjData
    qs: np.ndarray

    def pinocchio_point(
        self, q: np.ndarray, frame: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, rotation and translational Jacobian of ``frame`` by Pinocchio."""
        m, d = self.pmodel, self.pdata
        pin.computeJointJacobians(m, d, q)
        pin.framesForwardKinematics(m, d, q)
        fid = m.getFrameId(frame)
        J = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        return d.oMf[fid].translation.copy(), d.oMf[fid].rotation.copy(), J

    def mujoco_point(self, q: np.ndarray, body: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, rotation and translational Jacobian of ``body`` by MuJoCo."""
        m, d = self.mmodel, self.mdata
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jacBody(m, d, jacp, None, b)
        return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy(), jacp


@pytest.fixture(scope="module", params=list(ARMS))
def arm(request) -> Arm:
    urdf = ARMS[request.param][0]
    pmodel = pin.buildModelFromUrdf(str(urdf))
    mmodel = build_model(urdf, 1e-3)  # the plant's own model, motors included
    lo, hi = pmodel.lowerPositionLimit, pmodel.upperPositionLimit
    rng = np.random.default_rng(2024)
    qs = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), size=(20, pmodel.nq))
    return Arm(
        request.param,
        urdf,
        build_kinematics(urdf),
        pmodel,
        pmodel.createData(),
        mmodel,
        mujoco.MjData(mmodel),
        qs,
    )


def _generator(script: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(Path(script).stem, ROBOTS / script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _mass_matrix(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    M = pin.crba(model, data, np.asarray(q, float))
    return np.triu(M) + np.triu(M, 1).T


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _rcm_jacobian(
    tip: np.ndarray, wrist: np.ndarray, J_tip: np.ndarray, J_wrist: np.ndarray, d: float
) -> np.ndarray:
    """d E_rcm / dq for E_rcm = (r - w) x (t - w) / d (2), by the product rule.

    From point Jacobians.
    """
    a, b = R_RCM - wrist, tip - wrist
    return (_skew(b) @ J_wrist + _skew(a) @ (J_tip - J_wrist)) / d


@pytest.mark.parametrize(
    "name", [n for n in ARMS if n != "lwr4"]
)  # lwr4: tests/unit/test_kinematics.py
def test_committed_urdf_is_what_the_generator_writes(name):
    urdf, script, kwargs = ARMS[name]
    assert _generator(script).generate(**kwargs) == urdf.read_text()


def test_casadi_pinocchio_and_mujoco_agree_on_tip_wrist_and_jacobians(arm):
    """tip, wrist, J_T, J_rcm and the shaft-normal basis N (flange x, y).

    From three implementations.
    """
    for q in arm.qs:
        out = arm.kin(q, R_RCM)
        for point in (arm.pinocchio_point, arm.mujoco_point):
            tip, _, J_tip = point(q, "tool_tip")
            wrist, _, J_wrist = point(q, "wrist")
            _, R_flange, _ = point(q, "flange")
            np.testing.assert_allclose(out["tip"], tip, atol=1e-9)
            np.testing.assert_allclose(out["wrist"], wrist, atol=1e-9)
            np.testing.assert_allclose(out["J_T"], J_tip, atol=1e-9)
            np.testing.assert_allclose(
                out["J_rcm"], _rcm_jacobian(tip, wrist, J_tip, J_wrist, arm.kin.d), atol=1e-9
            )
            np.testing.assert_allclose(out["N"], R_flange[:, :2], atol=1e-9)


def test_mujoco_mass_matrix_is_pinocchio_crba(arm):
    """Same masses and joint-space inertia M(q) from the one URDF, in the plant's MuJoCo model."""
    M_mj = np.zeros((arm.mmodel.nv, arm.mmodel.nv))
    for q in arm.qs[:5]:
        arm.mdata.qpos[:] = q
        mujoco.mj_forward(arm.mmodel, arm.mdata)
        mujoco.mj_fullM(arm.mmodel, arm.mdata, M_mj)
        np.testing.assert_allclose(M_mj, _mass_matrix(arm.pmodel, arm.pdata, q), atol=1e-9)
    assert np.isclose(sum(i.mass for i in arm.pmodel.inertias), arm.mmodel.body_mass.sum())


def test_wrist_flange_and_tip_are_collinear_on_the_flange_z_axis(arm):
    """The tool is straight.

    d = |tip - wrist| is constant and the flange z axis points from wrist to tip.
    """
    for q in arm.qs:
        tip, _, _ = arm.pinocchio_point(q, "tool_tip")
        wrist, _, _ = arm.pinocchio_point(q, "wrist")
        flange, R_flange, _ = arm.pinocchio_point(q, "flange")
        assert np.isclose(np.linalg.norm(tip - wrist), arm.kin.d, atol=1e-12)
        np.testing.assert_allclose((tip - wrist) / arm.kin.d, R_flange[:, 2], atol=1e-12)
        np.testing.assert_allclose(np.cross(flange - wrist, R_flange[:, 2]), 0.0, atol=1e-12)


def test_last_joint_rolls_about_the_shaft(arm):
    """Its column is zero in J_T and J_rcm; the 6-joint arm, joint 7 locked, has no such joint."""
    rolls = arm.name != "lwr4_6dof"
    for q in arm.qs:
        out = arm.kin(q, R_RCM)
        last = np.concatenate([out["J_T"][:, -1], out["J_rcm"][:, -1]])
        if rolls:
            np.testing.assert_allclose(last, 0.0, atol=1e-12)
        else:
            assert np.linalg.norm(out["J_T"][:, -1]) > 1e-3


def test_inertias_satisfy_the_triangle_inequality(arm):
    for inertia, name in zip(arm.pmodel.inertias, arm.pmodel.names):
        A, B, C = principal_moments(inertia.inertia)
        assert A > 0 and A + B >= C * (1 - 1e-12), name
    for (
        frame
    ) in arm.pmodel.frames:  # fixed links are merged into their joint's inertia by Pinocchio
        if frame.type == pin.FrameType.BODY:
            A, B, C = principal_moments(frame.inertia.inertia)
            assert A + B >= C * (1 - 1e-12), frame.name


@pytest.mark.parametrize("name", SHIPPED)
def test_urdf_limits_are_the_cited_numbers(name):
    """Pinocchio and the plant's MuJoCo model read the makers' limits.

    Position, velocity and torque limits.
    """
    urdf = ARMS[name][0]
    lower, upper, velocity, torque = CITED_LIMITS[name]
    model = pin.buildModelFromUrdf(str(urdf))
    np.testing.assert_allclose(model.lowerPositionLimit, lower, rtol=1e-11)
    np.testing.assert_allclose(model.upperPositionLimit, upper, rtol=1e-11)
    np.testing.assert_allclose(model.velocityLimit, velocity, rtol=1e-11)
    np.testing.assert_allclose(model.effortLimit, torque, rtol=1e-12)
    mj = build_model(urdf, 1e-3)
    np.testing.assert_allclose(mj.jnt_range, np.column_stack([lower, upper]), rtol=1e-11)
    np.testing.assert_allclose(
        np.column_stack(effort_limits(mj)), np.column_stack([-torque, torque]), rtol=1e-12
    )


def test_iiwa14_link_lengths_are_the_data_sheet_s():
    """Shoulder 0.36 m above the base, at any q.

    Shoulder-elbow 0.42, elbow-wrist 0.40, wrist-flange 0.126 m.

    The shoulder, elbow and wrist centres are the origins of joints 2, 4 and 6
    (where axes 1-2-3, 3-4-5 and 5-6-7 meet).
    """
    model = pin.buildModelFromUrdf(str(ARMS["iiwa14"][0]))
    data = model.createData()
    rng = np.random.default_rng(3)
    for q in rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(10, 7)):
        pin.framesForwardKinematics(model, data, q)
        shoulder, elbow, wrist = (data.oMi[j].translation for j in (2, 4, 6))
        flange = data.oMf[model.getFrameId("flange")].translation
        np.testing.assert_allclose(shoulder, [0.0, 0.0, 0.36], atol=1e-12)
        lengths = [
            np.linalg.norm(b - a) for a, b in ((shoulder, elbow), (elbow, wrist), (wrist, flange))
        ]
        np.testing.assert_allclose(lengths, [0.42, 0.40, 0.126], atol=1e-12)
        np.testing.assert_allclose(
            data.oMf[model.getFrameId("wrist")].translation, wrist, atol=1e-12
        )


def _craig_dh(q: np.ndarray) -> np.ndarray:
    """Flange pose of the Panda from Franka's modified DH table.

    Written out independently of the generator.
    """
    rows = [
        (0, 0, 0.333),
        (0, -np.pi / 2, 0),
        (0, np.pi / 2, 0.316),
        (0.0825, np.pi / 2, 0),
        (-0.0825, -np.pi / 2, 0.384),
        (0, np.pi / 2, 0),
        (0.088, np.pi / 2, 0),
        (0, 0, 0.107),
    ]
    T = np.eye(4)
    for (a, alpha, d), theta in zip(rows, [*q, 0.0]):
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
        T = T @ np.array(
            [
                [ct, -st, 0, a],
                [st * ca, ct * ca, -sa, -sa * d],
                [st * sa, ct * sa, ca, ca * d],
                [0, 0, 0, 1],
            ]
        )
    return T


def test_panda_flange_is_franka_s_modified_dh_chain():
    model = pin.buildModelFromUrdf(str(ARMS["panda"][0]))
    data = model.createData()
    rng = np.random.default_rng(4)
    for q in rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(10, 7)):
        pin.framesForwardKinematics(model, data, q)
        flange = data.oMf[model.getFrameId("flange")]
        T = _craig_dh(q)
        np.testing.assert_allclose(flange.translation, T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(flange.rotation, T[:3, :3], atol=1e-12)


def test_test_arms_are_the_lwr4_with_a_locked_and_an_added_joint():
    """6 joints: the LWR4+ with q7 = 0; 8 joints: the LWR4+ turned.

    Turned by theta about z at (0.1, 0, 0.05).
    """
    kin7, kin6, kin8 = (build_kinematics(ARMS[n][0]) for n in ("lwr4", "lwr4_6dof", "lwr4_8dof"))
    assert (kin6.nq, kin8.nq) == (6, 8)
    rng = np.random.default_rng(5)
    for q, theta in zip(rng.uniform(-1.5, 1.5, size=(10, 7)), rng.uniform(-2.5, 2.5, 10)):
        q[6] = 0.0
        lwr4, six, eight = (
            kin7(q, R_RCM),
            kin6(q[:6], R_RCM),
            kin8(np.concatenate([[theta], q]), R_RCM),
        )
        np.testing.assert_allclose(six["tip"], lwr4["tip"], atol=1e-12)
        np.testing.assert_allclose(six["E_rcm"], lwr4["E_rcm"], atol=1e-12)
        turn = rotation_rpy((0.0, 0.0, theta))
        for point in ("tip", "wrist"):
            np.testing.assert_allclose(
                eight[point], [0.1, 0.0, 0.05] + turn @ lwr4[point], atol=1e-12
            )


def _robot_data(name: str) -> dict:
    with open(ROBOTS / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


@pytest.mark.parametrize("name", SHIPPED)
def test_robot_data_file(name):
    """The format the loader reads: URDF next to it, frames in it.

    Gains per joint, accelerations only where published.
    """
    data = _robot_data(name)
    assert (
        set(data) <= {"description", "urdf", "frames", "limits", "controller"}
        and data["description"]
    )
    urdf = ROBOTS / data["urdf"]
    assert urdf == ARMS[name][0]
    model = pin.buildModelFromUrdf(str(urdf))
    assert data["frames"] == {"wrist": "wrist", "flange": "flange", "tip": "tool_tip"}
    assert all(model.existFrame(frame) for frame in data["frames"].values())
    assert set(data["controller"]) == {"kp", "kd"}
    for gains in data["controller"].values():
        assert len(gains) == model.nq and all(g > 0 for g in gains)
    torque_derived = {
        "lwr4": [11.0] * 7,
        "iiwa14": [15.0] * 7,
    }  # test_torque_derived_acceleration_limits_...
    assert data.get("limits", {}).get("acceleration") == (
        PANDA_ACCELERATION if name == "panda" else torque_derived[name]
    )


@pytest.mark.parametrize("name", SHIPPED)
def test_scenario_names_the_robot_and_gets_its_default_gains(name):
    gains = _robot_data(name)["controller"]
    problem = qpbench.load_problem(SCENARIOS[name])
    assert problem.robot.name == name and problem.robot_file == ARMS[name][0]
    for key in ("kp", "kd"):
        assert problem.file_sections["controller"][key] == gains[key]
    if name == "lwr4":
        assert gains == TABLE_I


def _mass_matrix_at(name: str, q: np.ndarray) -> np.ndarray:
    model = pin.buildModelFromUrdf(str(ARMS[name][0]))
    return _mass_matrix(model, model.createData(), q)


@pytest.mark.parametrize("name", SHIPPED)
def test_controller_gains_meet_the_design_rule(name):
    """At q0: natural frequencies of M^-1 K_N above the task gains.

    And dt eig(M^-1 K_D) below 2 (docs/harness.md).

    The LWR4+'s Table I gains meet it as written (5.5 rad/s against k = 5 /s,
    1.0 against 2); the other arms' gains are :func:`qpbench.problems.robots.gains.impedance_gains`
    at their scenario's q0, with twice the margin on both sides.
    """
    problem = qpbench.load_problem(SCENARIOS[name])
    gains = _robot_data(name)["controller"]
    kp, kd = np.array(gains["kp"]), np.array(gains["kd"])
    M = _mass_matrix_at(name, problem.q0)
    omega, damping = impedance_modes(M, kp, kd, problem.dt)
    k_task = max(problem.weights["k1"], problem.weights["k2"])
    assert omega.min() > k_task and damping < 2.0
    if name != "lwr4":
        designed = impedance_gains(M)
        np.testing.assert_array_equal(designed[0], kp)
        np.testing.assert_array_equal(designed[1], kd)
        assert omega.min() >= 2 * k_task and damping <= 0.5


@pytest.mark.parametrize("name", ["iiwa14", "panda"])
def test_designed_gains_keep_the_torque_hold_stable_across_the_joint_range(name):
    """dt eig(M^-1 K_D) < 2 at 200 seeded configurations inside the limits, not only at q0."""
    model = pin.buildModelFromUrdf(str(ARMS[name][0]))
    data = model.createData()
    gains = _robot_data(name)["controller"]
    rng = np.random.default_rng(6)
    for q in rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(200, model.nq)):
        _, damping = impedance_modes(_mass_matrix(model, data, q), gains["kp"], gains["kd"], 1e-3)
        assert damping < 2.0


def test_impedance_gains_formula():
    """K_N = omega^2 m, K_D = 2 zeta omega m with m = sqrt(M_ii / (M^-1)_ii).

    A decoupled M gives m = M_ii.
    """
    M = np.diag([2.0, 0.5])
    kp, kd = impedance_gains(M, omega=10.0, zeta=0.5)
    np.testing.assert_array_equal(kp, [200.0, 50.0])
    np.testing.assert_array_equal(kd, [20.0, 5.0])
    omega, damping = impedance_modes(M, kp, kd, 1e-3)
    np.testing.assert_allclose(omega, [10.0, 10.0])
    assert np.isclose(damping, 1e-3 * 10.0)


@pytest.mark.parametrize("name", ["iiwa14", "panda"])
def test_scenario_starts_with_the_tool_down_through_the_trocar(name):
    """q0 inside the limits with margin, shaft within 15 degrees of the vertical.

    And the trocar on the shaft.
    """
    problem = qpbench.load_problem(SCENARIOS[name])
    frac = (problem.q0 - problem.q_min) / (problem.q_max - problem.q_min)
    assert frac.min() > 0.1 and frac.max() < 0.9
    out = problem.kinematics(problem.q0, problem.rcm)
    axis = (out["tip"] - out["wrist"]) / problem.kinematics.d
    assert axis[2] < -np.cos(np.deg2rad(15))
    np.testing.assert_allclose(out["E_rcm"], 0.0, atol=1e-12)
    task = np.vstack([out["J_T"], out["N"].T @ out["J_rcm"]])
    assert np.linalg.svd(task, compute_uv=False)[4] > 0.03  # the LWR4+ scenario's is 0.039


@pytest.mark.parametrize("name", ["iiwa14", "panda"])
def test_sinusoid_is_tracked_in_the_kinematic_loop(name):
    """Issue 15's acceptance: tip RMS <= 0.05 mm and RCM max <= 0.05 mm.

    With daqp-native, the whole 10 s.
    """
    summary = qpbench.run(SCENARIOS[name], "daqp-native", plant="kinematic").summary
    assert summary["failures"] == 0
    assert summary["tip_rms_mm"] <= 0.05
    assert summary["rcm_max_mm"] <= 0.05


def test_inertial_re_expressed_matches_pinocchio():
    """com and inertia moved to another frame of the same body, against pin.Inertia.se3Action."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 3))
    source = Inertial(2.5, rng.normal(size=3) * 0.1, A @ A.T * 0.01 + np.eye(3) * 0.01)
    T_source, T_link = (
        np.vstack(
            [
                np.hstack([rotation_rpy(rng.uniform(-3, 3, 3)), rng.normal(size=(3, 1))]),
                [0, 0, 0, 1],
            ]
        )
        for _ in range(2)
    )
    moved = source.re_expressed(T_source, T_link)
    T_ls = np.linalg.inv(T_link) @ T_source
    expected = pin.SE3(T_ls[:3, :3], T_ls[:3, 3]).act(
        pin.Inertia(source.mass, source.com, source.inertia)
    )
    np.testing.assert_allclose(moved.com, expected.lever, atol=1e-12)
    np.testing.assert_allclose(moved.inertia, expected.inertia, atol=1e-12)


def test_rotation_rpy_is_pinocchio_s():
    for rpy in np.random.default_rng(8).uniform(-3, 3, size=(10, 3)):
        np.testing.assert_allclose(rotation_rpy(rpy), pin.rpy.rpyToMatrix(*rpy), atol=1e-14)


def test_cylinder_between_two_points():
    cyl = Cylinder.between((0.0, 0.0, 0.0), (0.0, -0.3, 0.4), 0.05)
    assert np.isclose(cyl.length, 0.5)
    np.testing.assert_allclose(cyl.xyz, [0.0, -0.15, 0.2])
    np.testing.assert_allclose(rotation_rpy(cyl.rpy)[:, 2], [0.0, -0.6, 0.8], atol=1e-15)


def test_writer_rejects_an_unphysical_inertia_and_a_broken_chain():
    with pytest.raises(ValueError, match="link bad: principal moments"):
        check_inertia("bad", Inertial.diagonal(1.0, (0, 0, 0), (0.1, 0.1, 0.3)))
    base = Link("base", Inertial.diagonal(1.0, (0, 0, 0), (0.1, 0.1, 0.1)))
    limits = Limits(-1.0, 1.0, 1.0, 10.0)
    stray = Joint("j1", "nowhere", "l1", axis=(0, 0, 1), limits=limits)
    with pytest.raises(ValueError, match="joint j1 must join base to l1"):
        write_arm_urdf(
            "arm", "test", base, [(stray, Link("l1", base.inertial))], Mount("l1"), Mount("l1")
        )
    with pytest.raises(ValueError, match="needs both an axis and limits"):
        Joint("j2", "base", "l2", axis=(0, 0, 1))


@pytest.mark.parametrize("name", ["lwr4", "iiwa14"])
def test_torque_derived_acceleration_limits_are_what_the_derivation_gives(name):
    """Robots without the maker's acceleration limits ship torque-derived ones.

    Rounded down (docs/robots.md).
    """
    from qpbench.model.robots import resolve_robot, torque_acceleration_limit

    robot = resolve_robot(name, problems_dir(), "test")
    derived = torque_acceleration_limit(robot.urdf, samples=500)
    assert robot.acceleration is not None and np.all(robot.acceleration == robot.acceleration[0])
    assert robot.acceleration[0] <= derived < robot.acceleration[0] + 1.5
    # at the shipped limit, every acceleration of the box is within the effort limits at random
    # states
    model = pin.buildModelFromUrdf(str(robot.urdf))
    data = model.createData()
    rng = np.random.default_rng(7)
    for _ in range(100):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        qdd = robot.acceleration * rng.choice([-1.0, 1.0], model.nv)
        tau = pin.rnea(model, data, q, np.zeros(model.nv), qdd)
        assert np.all(np.abs(tau) <= model.effortLimit)
