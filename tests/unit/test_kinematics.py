"""CasADi kinematics against Pinocchio, MuJoCo and finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from qpbench.model.kinematics import joint_axes


@pytest.fixture(scope="module")
def pinocchio_model(sinusoid):
    model = pin.buildModelFromUrdf(str(sinusoid.robot_file))
    return model, model.createData()


@pytest.fixture(scope="module")
def mujoco_model(sinusoid):
    model = mujoco.MjModel.from_xml_path(str(sinusoid.robot_file))
    return model, mujoco.MjData(model)


def test_flange_height_at_zero(sinusoid, pinocchio_model):
    model, data = pinocchio_model
    pin.framesForwardKinematics(model, data, np.zeros(7))
    flange = data.oMf[model.getFrameId("flange")].translation
    np.testing.assert_allclose(flange, [0.0, 0.0, 1.1785], atol=1e-12)
    tip = sinusoid.kinematics(np.zeros(7), sinusoid.rcm)["tip"]
    np.testing.assert_allclose(tip - flange, [0.0, 0.0, 0.35], atol=1e-12)


def test_joint_axes_as_in_the_lwr_description(sinusoid, pinocchio_model):
    axes = np.array(joint_axes(pinocchio_model[0]))
    expected = [[0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1]]
    np.testing.assert_array_equal(axes, expected)


def test_tip_and_jacobian_match_pinocchio(sinusoid, pinocchio_model, random_configurations):
    model, data = pinocchio_model
    tip_id, wrist_id = model.getFrameId("tool_tip"), model.getFrameId("wrist")
    for q in random_configurations:
        out = sinusoid.kinematics(q, sinusoid.rcm)
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        J = pin.getFrameJacobian(model, data, tip_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        np.testing.assert_allclose(out["tip"], data.oMf[tip_id].translation, atol=1e-9)
        np.testing.assert_allclose(out["wrist"], data.oMf[wrist_id].translation, atol=1e-9)
        np.testing.assert_allclose(out["J_T"], J, atol=1e-9)


def test_tip_and_jacobian_match_mujoco(sinusoid, mujoco_model, random_configurations):
    model, data = mujoco_model
    tip_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "tool_tip")
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for q in random_configurations:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacBody(model, data, jacp, jacr, tip_body)
        out = sinusoid.kinematics(q, sinusoid.rcm)
        np.testing.assert_allclose(out["tip"], data.xpos[tip_body], atol=1e-9)
        np.testing.assert_allclose(out["J_T"], jacp, atol=1e-9)


def test_urdf_is_what_the_generator_writes(sinusoid):
    import importlib.util

    script = sinusoid.robot_file.with_name("generate_lwr4_urdf.py")
    spec = importlib.util.spec_from_file_location("generate_lwr4_urdf", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.generate() == sinusoid.robot_file.read_text()


def test_mujoco_and_pinocchio_read_the_same_dynamics(sinusoid, pinocchio_model, mujoco_model):
    """Same masses and joint-space inertia M(q) from the one URDF."""
    pmodel, pdata = pinocchio_model
    mmodel, mdata = mujoco_model
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 7)
        M_pin = pin.crba(pmodel, pdata, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        mdata.qpos[:] = q
        mujoco.mj_forward(mmodel, mdata)
        M_mj = np.zeros((7, 7))
        mujoco.mj_fullM(mmodel, mdata, M_mj)
        np.testing.assert_allclose(M_mj, M_pin, atol=1e-9)
    assert np.isclose(sum(i.mass for i in pmodel.inertias), mmodel.body_mass.sum())


def test_rcm_error_is_equation_2(sinusoid, pinocchio_model, random_configurations):
    """E_rcm = (r_rcm - r_{m-1}) x (r_m - r_{m-1}) / d, with d constant."""
    model, data = pinocchio_model
    for q in random_configurations[:10]:
        pin.framesForwardKinematics(model, data, q)
        tip = data.oMf[model.getFrameId("tool_tip")].translation
        wrist = data.oMf[model.getFrameId("wrist")].translation
        d = np.linalg.norm(tip - wrist)
        assert np.isclose(d, sinusoid.kinematics.d, atol=1e-12)
        expected = np.cross(sinusoid.rcm - wrist, tip - wrist) / d
        np.testing.assert_allclose(
            sinusoid.kinematics(q, sinusoid.rcm)["E_rcm"], expected, atol=1e-12
        )


def _central_difference(f, q, eps=1e-6):
    columns = []
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = eps
        columns.append((f(q + e) - f(q - e)) / (2 * eps))
    return np.stack(columns, axis=-1)


def test_jacobians_match_finite_differences(sinusoid, random_configurations):
    kin = sinusoid.kinematics
    for q in random_configurations[:10]:
        out = kin(q, sinusoid.rcm)
        np.testing.assert_allclose(
            out["J_T"], _central_difference(lambda x: kin(x, sinusoid.rcm)["tip"], q), atol=1e-8
        )
        J_rcm_fd = _central_difference(lambda x: kin(x, sinusoid.rcm)["E_rcm"], q)
        np.testing.assert_allclose(out["J_rcm"], J_rcm_fd, atol=1e-8)


def test_h_i_and_J_diamond_h_match_finite_differences(sinusoid, random_configurations):
    """h_i = dJ_T/dq_i (14); row i of J◇h is vec(J_T h_i^T)^T (18)."""
    kin = sinusoid.kinematics
    for q in random_configurations[:10]:
        out = kin(q, sinusoid.rcm)
        h = _central_difference(
            lambda x: kin(x, sinusoid.rcm)["J_T"], q
        )  # (3, 7, 7): h[..., i] = h_i
        expected = np.stack([(out["J_T"] @ h[..., i].T).ravel(order="F") for i in range(7)])
        np.testing.assert_allclose(out["JdH"], expected, atol=1e-7)


def test_manipulability_and_its_gradient(sinusoid, random_configurations):
    """mu of (5), and (J◇h) psi = grad log mu with psi = vec((J J^T)^-1) (17)."""
    kin = sinusoid.kinematics
    for q in random_configurations[:10]:
        out = kin(q, sinusoid.rcm)
        J = out["J_T"]
        assert np.isclose(out["mu"], np.sqrt(np.linalg.det(J @ J.T)), rtol=1e-12)
        psi = np.linalg.inv(J @ J.T).ravel(order="F")
        grad_fd = _central_difference(lambda x: np.array([np.log(kin(x, sinusoid.rcm)["mu"])]), q)[
            0
        ]
        np.testing.assert_allclose(out["JdH"] @ psi, grad_fd, atol=1e-7)


def test_tool_roll_joint_does_not_move_tip_or_rcm(sinusoid, random_configurations):
    """Joint 7 rolls about the shaft: its column is zero in J_T and J_rcm."""
    for q in random_configurations[:10]:
        out = sinusoid.kinematics(q, sinusoid.rcm)
        np.testing.assert_allclose(out["J_T"][:, 6], 0.0, atol=1e-12)
        np.testing.assert_allclose(out["J_rcm"][:, 6], 0.0, atol=1e-12)


def test_shaft_normal_basis(sinusoid, random_configurations):
    for q in random_configurations[:10]:
        out = sinusoid.kinematics(q, sinusoid.rcm)
        axis = (out["tip"] - out["wrist"]) / sinusoid.kinematics.d
        np.testing.assert_allclose(out["N"].T @ out["N"], np.eye(2), atol=1e-12)
        np.testing.assert_allclose(out["N"].T @ axis, 0.0, atol=1e-12)
