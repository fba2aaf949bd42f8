"""Seeded initial states of ``[initial]`` (qpbench.model.initial).

Geometry checked with Pinocchio, seeding, bad keys.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import qpbench
from qpbench.model import initial
from qpbench.model.paths import problems_dir
from qpbench.model.scenario import ScenarioError

SEEDS = range(8)


def scenario(tmp_path: Path, initial_lines: str, name: str = "start") -> Path:
    """``sinusoid.toml`` with the given ``[initial]`` section, written into ``tmp_path``."""
    text = (problems_dir() / "sinusoid.toml").read_text()
    path = tmp_path / f"{name}.toml"
    path.write_text(f"{text}\n[initial]\n{initial_lines}\n")
    return path


def pinocchio_points(problem: qpbench.Problem, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool tip and wrist of ``q`` by Pinocchio's forward kinematics.

    Independent of the CasADi graph.
    """
    model = pin.buildModelFromUrdf(str(problem.robot_file))
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return (
        data.oMf[model.getFrameId("tool_tip")].translation.copy(),
        data.oMf[model.getFrameId("wrist")].translation.copy(),
    )


def rcm_error(problem: qpbench.Problem, q: np.ndarray) -> float:
    """|E_rcm| of (2), ``|(r_rcm - wrist) x (tip - wrist)| / d``, from Pinocchio's points (m)."""
    tip, wrist = pinocchio_points(problem, q)
    return float(
        np.linalg.norm(np.cross(problem.rcm - wrist, tip - wrist)) / np.linalg.norm(tip - wrist)
    )


def test_random_q0_is_the_original_uniform_perturbation():
    nominal = qpbench.load_problem("sinusoid")
    for seed in SEEDS:
        problem = qpbench.load_problem("sinusoid_random", seed=seed)
        rng = np.random.default_rng(seed)
        expected = np.clip(
            nominal.q0 + rng.uniform(-0.05, 0.05, 7), nominal.q_min + 1e-3, nominal.q_max - 1e-3
        )
        np.testing.assert_array_equal(problem.q0, expected)
        np.testing.assert_array_equal(problem.rcm, nominal.rcm)


@pytest.fixture(scope="module")
def poses(tmp_path_factory):
    path = scenario(
        tmp_path_factory.mktemp("pose"),
        "random_pose = true\nself_motion_spread = 0.6\n"
        "insertion_min = 0.08\ninsertion_max = 0.16\nlimit_margin = 0.1",
    )
    return qpbench.load_nominal(path), [qpbench.load_problem(path, seed=seed) for seed in SEEDS]


def test_random_pose_puts_the_shaft_through_the_trocar_at_a_drawn_depth(poses):
    nominal, problems = poses
    tip0, _ = pinocchio_points(nominal, nominal.q0)
    axis = (tip0 - nominal.rcm) / np.linalg.norm(tip0 - nominal.rcm)
    depths = []
    for problem in problems:
        np.testing.assert_array_equal(problem.rcm, nominal.rcm)
        assert rcm_error(problem, problem.q0) < 1e-10
        tip, _ = pinocchio_points(problem, problem.q0)
        depth = float((tip - problem.rcm) @ axis)
        assert (
            np.linalg.norm(np.cross(tip - problem.rcm, axis)) < 1e-10
        )  # on the nominal shaft line
        assert 0.08 - 1e-12 <= depth <= 0.16 + 1e-12
        assert np.all(problem.q0 >= problem.q_min + 0.1) and np.all(
            problem.q0 <= problem.q_max - 0.1
        )
        offsets = initial.start_offsets(problem)
        assert offsets["start_rcm_mm"] < 1e-7
        assert offsets["start_insertion_mm"] == pytest.approx(1e3 * depth, abs=1e-6)
        assert offsets["start_tip_mm"] == pytest.approx(1e3 * abs(depth - 0.12), abs=1e-6)
        depths.append(depth)
    assert np.ptp(depths) > 0.03  # the depth is drawn, not fixed


def test_random_pose_without_depth_range_is_a_self_motion(tmp_path):
    path = scenario(tmp_path, "random_pose = true\nself_motion_spread = 0.5")
    nominal = qpbench.load_nominal(path)
    tip0, wrist0 = pinocchio_points(nominal, nominal.q0)
    elbow_moves = []
    for seed in SEEDS:
        problem = qpbench.load_problem(path, seed=seed)
        tip, wrist = pinocchio_points(problem, problem.q0)
        np.testing.assert_allclose(
            tip, tip0, atol=1e-11
        )  # the tip stays, and so does the shaft line
        np.testing.assert_allclose(wrist, wrist0, atol=1e-9)
        dq = problem.q0 - nominal.q0
        elbow_moves.append(
            np.linalg.norm(dq[:6])
        )  # joint 7 rolls the tool; joints 1-6 move the elbow
    assert min(elbow_moves) > 1e-3 and max(elbow_moves) > 0.1


def test_random_offsets_have_their_size_and_directions(tmp_path):
    path = scenario(
        tmp_path,
        "random_tip_offset = 0.004\nrandom_rcm_offset = 0.003\ntip_offset = [0.001, 0.0, 0.0]",
    )
    nominal = qpbench.load_nominal(path)
    tip0, wrist0 = pinocchio_points(nominal, nominal.q0)
    axis = (tip0 - wrist0) / np.linalg.norm(tip0 - wrist0)
    tips, rcms = [], []
    for seed in range(60):
        problem = qpbench.load_problem(path, seed=seed)
        tip_shift = problem.trajectory.center - nominal.trajectory.center - [0.001, 0.0, 0.0]
        rcm_shift = problem.rcm - nominal.rcm
        assert np.linalg.norm(tip_shift) == pytest.approx(0.004, abs=1e-15)
        assert np.linalg.norm(rcm_shift) == pytest.approx(0.003, abs=1e-15)
        assert abs(rcm_shift @ axis) < 1e-15  # normal to the shaft
        assert rcm_error(problem, problem.q0) == pytest.approx(0.003, abs=1e-12)
        assert initial.start_offsets(problem)["start_rcm_mm"] == pytest.approx(3.0, abs=1e-9)
        tips.append(tip_shift / 0.004)
        rcms.append(rcm_shift / 0.003)
    # isotropic: the mean direction of 60 unit vectors is near 0 (its norm is ~0.13 for a uniform
    # law)
    assert (
        np.linalg.norm(np.mean(tips, axis=0)) < 0.35
        and np.linalg.norm(np.mean(rcms, axis=0)) < 0.35
    )
    assert (
        min(abs(np.array(tips)[:, 2])) < 0.3 and max(abs(np.array(tips)[:, 2])) > 0.7
    )  # not confined to a plane


def test_each_draw_has_its_own_stream(tmp_path):
    both = scenario(tmp_path, "random_pose = true\nrandom_tip_offset = 0.004", name="both")
    pose = scenario(tmp_path, "random_pose = true", name="pose")
    for seed in (0, 5):
        a, b = qpbench.load_problem(both, seed=seed), qpbench.load_problem(pose, seed=seed)
        np.testing.assert_array_equal(a.q0, b.q0)
        np.testing.assert_array_equal(a.q0, qpbench.load_problem(both, seed=seed).q0)
    assert not np.array_equal(
        qpbench.load_problem(pose, seed=1).q0, qpbench.load_problem(pose, seed=2).q0
    )


def test_shipped_random_start_draws_every_kind_of_start():
    problem = qpbench.load_problem("random_start", seed=0)
    spec = problem.file_sections["initial"]
    assert spec["random_pose"] and spec["random_tip_offset"] > 0 and spec["random_rcm_offset"] > 0
    offsets = initial.start_offsets(problem)
    assert offsets["start_rcm_mm"] == pytest.approx(1e3 * spec["random_rcm_offset"], abs=1e-6)


@pytest.mark.parametrize(("lines", "key"), [
    ("random_pose = true\nrandom_q0 = true", "random_pose"),
    ("random_pose = true\ninsertion_min = 0.1", "insertion_min"),
    ("insertion_min = 0.1\ninsertion_max = 0.12", "insertion_min"),
    ("random_pose = true\ninsertion_min = 0.14\ninsertion_max = 0.1", "insertion_min"),
    ("random_pose = true\ninsertion_min = 0.1\ninsertion_max = 0.5", "insertion_max"),
    ("random_pose = true\nlimit_margin = 2.0", "random_pose"),
    ("random_tip_offset = -0.01", "random_tip_offset"),
    ("random_rcm_offset = [0.01]", "random_rcm_offset"),
    ("self_motion_spread = true", "self_motion_spread"),
])  # fmt: skip
def test_bad_initial_keys_name_the_file_and_the_key(tmp_path, lines, key):
    path = scenario(tmp_path, lines)
    with pytest.raises(ScenarioError, match=rf"{re.escape(str(path))}: \[initial\] {key}"):
        qpbench.load_problem(path, seed=3)
