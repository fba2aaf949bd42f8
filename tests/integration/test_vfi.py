"""Formulation ``vfi`` (issue 25): the RCM as a vector-field inequality (Marinho et al., T-RO 2019).

The row of ``dD/dt <= -eta (D - r^2)``, D = |E_rcm|^2, against finite differences of D and
against Pinocchio's kinematics; its rate limited to what the box reaches; the closed loop from
starts outside the radius (the ``random_start`` distribution) and along the nominal sinusoid;
the scenario keys; the backends that refuse it.  The tolerance suite covers it in
``tests/integration/test_backends_qp.py``, the compiled tick and the exported controller in
``tests/integration/test_compiled_tick.py``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner

import qpbench
from qpbench.cli import cli
from qpbench.model.qp import VFI_SLACK_SCALE
from qpbench.model.bounds import RCM_REACH_MARGIN, reachable_rate
from qpbench.model.scenario import DEFAULT_TROCAR_RADIUS, DEFAULT_VFI_ETA, ScenarioError

NQ = 7
#: The backends that solve equality tasks only (``Backend.inequality_refusal``).
REFUSING = ("nullspace", "vprnn", "vprnn-paper", "lex:daqp-native", "daqp-hqp", "daqp-hqp-compiled")


@pytest.fixture(scope="module")
def vfi(problems_by_formulation) -> qpbench.Problem:
    return problems_by_formulation["vfi"]


def near_trocar(problem: qpbench.Problem, count: int, seed: int) -> list[np.ndarray]:
    """``count`` seeded configurations near q0, the shaft 0.1 to 20 mm off the trocar."""
    rng = np.random.default_rng(seed)
    return [problem.q0 + rng.normal(0.0, 0.02, NQ) for _ in range(count)]


def squared_distance(problem: qpbench.Problem, q: np.ndarray) -> float:
    """D = |E_rcm|^2 (2): the squared distance from the trocar point to the shaft line."""
    return float(np.sum(problem.kinematics(q, problem.rcm)["E_rcm"] ** 2))


def with_trocar(problem: qpbench.Problem, **keys: float) -> qpbench.Problem:
    """``problem`` with ``[trocar]`` keys changed (its params re-packed from the file sections)."""
    sections = copy.deepcopy(problem.file_sections)
    sections["trocar"].update(keys)
    return replace(problem, file_sections=sections)


# ----------------------------------------------------------------- the row and its rate
def test_the_row_is_the_derivative_of_D_by_finite_differences(vfi):
    """``2 r A[3, :nq]`` is dD/dq (Marinho et al.'s J_D): central differences to 1e-7."""
    r = vfi.sections.trocar.radius
    for q in near_trocar(vfi, 10, 1):
        row = vfi.instance(q, 0.3).A[3, :NQ]
        h = 1e-6
        fd = [
            (squared_distance(vfi, q + h * e) - squared_distance(vfi, q - h * e)) / (2 * h)
            for e in np.eye(NQ)
        ]
        scale = np.abs(fd).max()
        assert 1e-3 * h < scale  # off the trocar: D has a gradient to compare
        np.testing.assert_allclose(2 * r * row, fd, rtol=0, atol=1e-7 * scale)


def test_the_row_and_its_rate_against_pinocchio(vfi):
    """D and J_D from Pinocchio's frames and Jacobians (not the CasADi graph), to 1e-10.

    Without the acceleration bounds the box reaches every rate here: ``b[3]`` is the rate itself.
    """
    vfi = replace(vfi, acceleration_bounds=False)
    model = pin.buildModelFromUrdf(str(vfi.robot_file))
    data = model.createData()
    tip_id, wrist_id = model.getFrameId("tool_tip"), model.getFrameId("wrist")
    r, eta = vfi.sections.trocar.radius, vfi.sections.trocar.eta
    for q in near_trocar(vfi, 10, 2):
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        tip, wrist = data.oMf[tip_id].translation, data.oMf[wrist_id].translation
        J_tip, J_wrist = (
            pin.getFrameJacobian(model, data, i, pin.LOCAL_WORLD_ALIGNED)[:3]
            for i in (tip_id, wrist_id)
        )
        a, b, d = vfi.rcm - wrist, tip - wrist, np.linalg.norm(tip - wrist)
        E = np.cross(a, b) / d  # (2)
        dE = (pin.skew(b) @ J_wrist + pin.skew(a) @ (J_tip - J_wrist)) / d
        D, J_D = float(E @ E), 2 * E @ dE
        inst = vfi.instance(q, 0.3)
        np.testing.assert_allclose(2 * r * inst.A[3, :NQ], J_D, rtol=0, atol=1e-10)
        lo, hi, row = inst.lb[:NQ], inst.ub[:NQ], inst.A[3, :NQ]
        assert row @ (lo + hi) / 2 - RCM_REACH_MARGIN * np.abs(row) @ (hi - lo) / 2 < inst.b[3]
        assert inst.b[3] == pytest.approx(eta * (r**2 - D) / (2 * r), rel=1e-9, abs=1e-15)
        assert inst.A[3, -1] == VFI_SLACK_SCALE and not inst.A[3, NQ:-1].any()
        assert inst.lb[-1] == 0.0 and inst.ub[-1] == math.inf


def test_the_slack_is_only_on_the_rcm_row_and_the_instance_certified(vfi):
    inst = vfi.instance(vfi.q0, 0.0)
    assert inst.P.shape == (NQ + 4, NQ + 4) and inst.A.shape == (4, NQ + 4)
    assert inst.certified() and inst.n_rcm == 1
    np.testing.assert_array_equal(inst.A[:3, -1], 0.0)
    np.testing.assert_array_equal(inst.A[:3, NQ : NQ + 3], -np.eye(3))  # soft's tip slack


def test_the_rate_is_raised_to_what_the_box_reaches():
    """``max(rate, c - margin w)``: bit for bit where reachable, else inside the box's interval."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        row = ca.DM(rng.normal(size=(1, NQ)))
        lo = ca.DM(rng.uniform(-1.0, 0.5, NQ))
        hi = lo + ca.DM(rng.uniform(0.0, 1.0, NQ))
        c = float(row @ (lo + hi) / 2)
        w = float(ca.fabs(row) @ (hi - lo) / 2)
        for rate in (c + 0.5 * w, c - 0.95 * w, c - 2 * w, c - RCM_REACH_MARGIN * w):
            out = float(reachable_rate(row, ca.DM(rate), lo, hi))
            if rate >= c - RCM_REACH_MARGIN * w:
                assert out == rate
            else:
                assert out == pytest.approx(c - RCM_REACH_MARGIN * w, abs=1e-15)
            assert out >= c - w  # some qdot of the box meets row qdot <= out


# ------------------------------------------------------------------------ the closed loop
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_from_outside_the_radius_D_falls_at_the_rate_eta_allows(seed):
    """``random_start`` (5 mm off the trocar, r = 1 mm): D - r^2 <= (D0 - r^2) e^(-eta t).

    On the kinematic plant (the controller's own motion), 1.5 s: never held, the bound holds at
    every tick (1 % and 1e-4 mm^2 for the discretization), and at the end the shaft line is within
    r + 0.01 mm of the trocar point; the summary's RCM threshold is r + [safety] rcm_mm.
    """
    problem = qpbench.load_problem("random_start", formulation="vfi", seed=seed)
    r_mm, eta = 1e3 * problem.sections.trocar.radius, problem.sections.trocar.eta
    result = qpbench.run(problem, "daqp-native", plant="kinematic", duration=1.5)
    assert result.summary["held_ticks"] == 0 and result.summary["failures"] == 0
    d = result.series["rcm_error_mm"]
    t = result.series["t"]
    excess = d**2 - r_mm**2  # D - r^2, mm^2
    assert d[0] == pytest.approx(5.0)
    bound = excess[0] * np.exp(-eta * t)
    assert np.all(excess <= 1.01 * bound + 1e-4), float(np.max(excess - bound))
    assert d[-1] < r_mm + 0.01  # e^(-7.5) of 24 mm^2: 1.0066 mm
    assert result.summary["rcm_radius_mm"] == r_mm
    assert result.summary["rcm_safety_mm"] == r_mm + problem.sections.safety.rcm_mm


def test_on_the_sinusoid_it_tracks_and_keeps_the_shaft_within_the_radius(vfi):
    """Kinematic plant, 2 s: |E_rcm| <= r (to 0.1 %) with the tip tracked as ``projected`` does."""
    result = qpbench.run(vfi, "daqp-native", plant="kinematic", duration=2.0)
    assert result.summary["held_ticks"] == 0
    assert result.series["rcm_error_mm"].max() <= 1e3 * DEFAULT_TROCAR_RADIUS * 1.001
    assert result.summary["tip_rms_mm"] <= 0.005


def test_a_larger_radius_is_a_larger_tolerance(vfi):
    """The instance's rate follows ``[trocar] radius`` and ``eta`` (their params)."""
    q = near_trocar(vfi, 1, 4)[0]
    D = squared_distance(vfi, q)
    for r, eta in ((0.002, 5.0), (0.01, 20.0)):
        problem = replace(with_trocar(vfi, radius=r, eta=eta), acceleration_bounds=False)
        inst = problem.instance(q, 0.3)
        assert inst.b[3] == pytest.approx(eta * (r**2 - D) / (2 * r), rel=1e-9)


def test_the_centering_weight_adds_the_h3_term_of_21_on_the_projected_rcm_rows(vfi):
    """``[trocar] centering`` w_c: P gains w_c Jr^T Jr and q gains -w_c Jr^T vr (Jr = N^T J_rcm,
    vr = -k2 N^T E_rcm), from the kinematics of the same state, nothing else."""
    q = near_trocar(vfi, 1, 5)[0]
    base = replace(vfi, acceleration_bounds=False)
    w_c = 3e4
    off, on = base.instance(q, 0.3), with_trocar(base, centering=w_c).instance(q, 0.3)
    kin = base.kinematics(q, base.rcm)
    Jr = kin["N"].T @ kin["J_rcm"]
    vr = -base.weights["k2"] * kin["N"].T @ kin["E_rcm"]
    np.testing.assert_allclose(on.P[:NQ, :NQ] - off.P[:NQ, :NQ], w_c * Jr.T @ Jr, atol=1e-9)
    np.testing.assert_allclose(on.q[:NQ] - off.q[:NQ], -w_c * Jr.T @ vr, atol=1e-9)
    np.testing.assert_array_equal(on.P[NQ:], off.P[NQ:])
    np.testing.assert_array_equal(on.A, off.A)
    assert vfi.sections.trocar.centering == 0.0


# -------------------------------------------------------------------- keys and refusals
def test_trocar_keys_have_documented_defaults_and_are_validated(tmp_path, vfi):
    assert (vfi.sections.trocar.radius, vfi.sections.trocar.eta) == (1e-3, 5.0)
    assert (DEFAULT_TROCAR_RADIUS, DEFAULT_VFI_ETA) == (1e-3, 5.0)
    text = (vfi.source).read_text()
    for value in ("-0.001", "0", '"1 mm"'):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace("[trocar]\n", f"[trocar]\nradius = {value}\n", 1))
        with pytest.raises(ScenarioError, match=r"\[trocar\] radius"):
            qpbench.load_problem(path)
    path.write_text(text.replace("[trocar]\n", "[trocar]\neta = -1\n", 1))
    with pytest.raises(ScenarioError, match=r"\[trocar\] eta: must be positive"):
        qpbench.load_problem(path)
    path.write_text(text.replace("[trocar]\n", "[trocar]\ncentering = -1\n", 1))
    with pytest.raises(ScenarioError, match=r"\[trocar\] centering"):
        qpbench.load_problem(path)


def test_the_equality_formulations_keep_a_zero_radius(problems_by_formulation):
    for formulation in ("projected", "soft", "hierarchy"):
        assert problems_by_formulation[formulation].rcm_radius == 0.0
    assert problems_by_formulation["vfi"].rcm_radius == DEFAULT_TROCAR_RADIUS


@pytest.mark.parametrize("name", REFUSING)
def test_backends_of_equality_tasks_refuse_vfi_in_one_line(vfi, name):
    with pytest.raises(ValueError, match=f"backend '{name}' does not solve formulation 'vfi'") as e:
        qpbench.run(vfi, name, plant="kinematic", duration=0.01)
    assert "\n" not in str(e.value)
    qpbench.backend(name).reset(vfi.with_formulation("projected"), vfi.q0)  # others: taken


def test_the_cli_says_so_in_one_line():
    result = CliRunner().invoke(
        cli, ["run", "sinusoid", "--formulation", "vfi", "--solver", "nullspace"]
    )
    assert result.exit_code != 0
    assert "backend 'nullspace' does not solve formulation 'vfi'" in result.output
