"""Trajectory types (qpbench.model.trajectories) and robots by name (qpbench.model.robots)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import qpbench
from qpbench.model.paths import problems_dir
from qpbench.model.trajectories import TRAJECTORIES, Context, make_trajectory

TYPES = {
    "sinusoid": "sinusoid",
    "circle": "circle",
    "waypoints": "waypoints",
    "min_jerk": "min_jerk",
}


@pytest.fixture(scope="module")
def problems():
    return {kind: qpbench.load_problem(name) for kind, name in TYPES.items()}


def test_every_type_has_a_shipped_scenario(problems):
    assert set(TRAJECTORIES) == set(problems)
    for kind, problem in problems.items():
        assert problem.trajectory.kind == kind


@pytest.mark.parametrize("kind", sorted(TYPES))
def test_compiled_target_is_the_metrics_target_bit_for_bit(problems, kind):
    """The graph of (22) and the harness evaluate one expression: X_d equal to the last bit."""
    problem = problems[kind]
    times = np.array([0.0, 0.2371, 1.0, 2.5, 4.999, problem.duration + 1.0])
    sampled = problem.trajectory.sample(times)
    for t, X in zip(times, sampled):
        inst = problem.instance(problem.q0, t)
        np.testing.assert_array_equal(inst.X_d, X)
        np.testing.assert_array_equal(problem.target(t)[0], X)


@pytest.mark.parametrize("kind", sorted(TYPES))
def test_velocity_is_the_derivative_of_the_position(problems, kind):
    trajectory = problems[kind].trajectory
    eps = 1e-6
    for t in (0.3, 1.7, 2.2, 3.9):
        fd = (trajectory(t + eps)[0] - trajectory(t - eps)[0]) / (2 * eps)
        np.testing.assert_allclose(trajectory(t)[1], fd, atol=1e-8)


def test_waypoints_spline_is_scipy_clamped_cubic_through_the_csv(problems):
    """Against an independent CubicSpline of the CSV.

    Same positions everywhere, at rest at both ends, C2.
    """
    problem = problems["waypoints"]
    table = np.loadtxt(problems_dir() / "waypoints.csv", delimiter=",", skiprows=1)
    start = problem.kinematics(problem.q0, problem.rcm)["tip"]
    spline = CubicSpline(table[:, 0], table[:, 1:], bc_type="clamped")
    times = np.linspace(0.0, table[-1, 0], 333)
    np.testing.assert_allclose(problem.trajectory.sample(times), start + spline(times), atol=1e-13)
    velocity, acceleration = problem.trajectory.derivatives(
        np.array([table[0, 0], table[-1, 0] - 1e-9])
    )
    np.testing.assert_allclose(velocity, 0.0, atol=1e-8)
    knots = table[1:-1, 0]
    before = problem.trajectory.derivatives(knots - 1e-7)[1]
    after = problem.trajectory.derivatives(knots + 1e-7)[1]
    np.testing.assert_allclose(before, after, atol=1e-5)  # continuous acceleration: C2


def test_min_jerk_moves_follow_the_closed_form_profile(problems):
    """X = P_i + (P_{i+1} - P_i)(10 s^3 - 15 s^4 + 6 s^5), s = (t - t_i) / T_i.

    At rest at every point.
    """
    trajectory = problems["min_jerk"].trajectory
    start = trajectory.center
    points = np.array([[0, 0, 0], [0.02, 0, 0], [0.02, 0.015, 0], [0, 0, 0]], float)
    breaks = 0.5 + np.concatenate([[0.0], np.cumsum([1.5, 1.5, 2.0])])
    for i in range(3):
        for s in (0.1, 0.5, 0.77):
            t = breaks[i] + s * (breaks[i + 1] - breaks[i])
            expected = (
                start + points[i] + (points[i + 1] - points[i]) * (10 * s**3 - 15 * s**4 + 6 * s**5)
            )
            np.testing.assert_allclose(trajectory(t)[0], expected, atol=1e-14)
    velocity, _ = trajectory.derivatives(breaks[:-1] + 1e-12)
    np.testing.assert_allclose(velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(trajectory(0.2)[0], start, atol=0)  # at rest before the first move


@pytest.mark.parametrize("kind", ["waypoints", "min_jerk"])
def test_new_types_track_in_closed_loop(kind):
    s = qpbench.run(kind, "daqp-native", plant="kinematic", duration=3.0).summary
    assert s["failures"] == 0 and s["tip_max_mm"] < 0.05 and s["rcm_max_mm"] < 0.05, s


def context(tmp_path: Path) -> Context:
    problem = qpbench.load_problem("waypoints")
    from qpbench.model.loading import tip_motion_check

    check = tip_motion_check(problem.kinematics, problem.q0, problem.rcm, problem.qd_max, None)
    return Context(problem.kinematics(problem.q0, problem.rcm)["tip"], tmp_path / "s.toml", check)


BAD_CSV = [
    ("wrong header", "time,x,y,z\n0,0,0,0\n1,0,0,0\n", r"must start with the header t,x,y,z"),
    ("one row", "t,x,y,z\n0,0,0,0\n", r"at least 2 rows"),
    (
        "not monotone",
        "t,x,y,z\n0,0,0,0\n2,0,0,0\n1,0,0,0\n",
        r"line 4: times must be non-negative and strictly increasing",
    ),
    ("not a number", "t,x,y,z\n0,0,0,0\n1,a,0,0\n", r"not a number"),
    ("NaN", "t,x,y,z\n0,0,0,0\n1,nan,0,0\n", r"every entry must be finite"),
    (
        "too fast",
        "t,x,y,z\n0,0,0,0\n0.01,0.05,0,0\n",
        r"\[trajectory\] file: the tip speed .* needs joint \d at .* rad/s, beyond its limit",
    ),
]


@pytest.mark.parametrize("text,message", [b[1:] for b in BAD_CSV], ids=[b[0] for b in BAD_CSV])
def test_bad_waypoint_file_is_a_clear_error(tmp_path, text, message):
    (tmp_path / "w.csv").write_text(text)
    with pytest.raises(qpbench.ScenarioError, match=message) as info:
        make_trajectory({"type": "waypoints", "file": "w.csv"}, context(tmp_path))
    assert "s.toml" in str(info.value)


def test_limit_check_can_be_turned_off(tmp_path):
    (tmp_path / "w.csv").write_text("t,x,y,z\n0,0,0,0\n0.01,0.05,0,0\n")
    trajectory = make_trajectory(
        {"type": "waypoints", "file": "w.csv", "check_limits": False}, context(tmp_path)
    )
    assert trajectory.breaks[-1] == 0.01


def test_key_of_another_type_is_refused(tmp_path):
    with pytest.raises(
        qpbench.ScenarioError, match=r"\[trajectory\] radius: not a key of type 'sinusoid'"
    ):
        make_trajectory(
            {"type": "sinusoid", "amplitude": [0.01, 0, 0], "frequency": 0.1, "radius": 0.1},
            context(tmp_path),
        )


def test_min_jerk_needs_one_duration_per_point(tmp_path):
    with pytest.raises(
        qpbench.ScenarioError, match=r"\[trajectory\] durations: expected 2 positive durations"
    ):
        make_trajectory(
            {"type": "min_jerk", "points": [[0.01, 0, 0], [0, 0, 0]], "durations": [1.0]},
            context(tmp_path),
        )


def test_a_scenario_copied_anywhere_finds_its_robot_by_name(tmp_path):
    shutil.copy(problems_dir() / "sinusoid.toml", tmp_path / "mine.toml")
    problem = qpbench.load_problem(tmp_path / "mine.toml")
    assert problem.robot.name == "lwr4" and problem.robot_file.name == "lwr4_tool.urdf"
    assert problem.file_sections["controller"]["kp"] == [80.0, 120.0, 60.0, 30.0, 20.0, 10.0, 10.0]


def test_unknown_robot_name_lists_the_shipped_ones(tmp_path):
    text = (problems_dir() / "sinusoid.toml").read_text().replace('robot = "lwr4"', 'robot = "ur5"')
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(qpbench.ScenarioError, match=r"robot: unknown robot 'ur5'; shipped: .*lwr4"):
        qpbench.load_problem(tmp_path / "s.toml")


def test_robot_data_file_is_validated(tmp_path):
    shutil.copy(problems_dir() / "robots" / "lwr4_tool.urdf", tmp_path)
    (tmp_path / "arm.toml").write_text('urdf = "lwr4_tool.urdf"\n[limits]\njerk = [1.0]\n')
    text = (
        (problems_dir() / "sinusoid.toml")
        .read_text()
        .replace('robot = "lwr4"', 'robot = "arm.toml"')
    )
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(qpbench.ScenarioError, match=r"arm.toml: unknown key \[limits\] 'jerk'"):
        qpbench.load_problem(tmp_path / "s.toml")


def test_bare_urdf_without_gains_fails_clearly_on_the_dynamic_plant(tmp_path):
    text = (
        (problems_dir() / "sinusoid.toml")
        .read_text()
        .replace('robot = "lwr4"', f'robot = "{problems_dir() / "robots" / "lwr4_tool.urdf"}"')
    )
    (tmp_path / "s.toml").write_text(text)
    problem = qpbench.load_problem(tmp_path / "s.toml")
    assert (
        qpbench.run(problem, "daqp-native", plant="kinematic", duration=0.05).summary["failures"]
        == 0
    )
    with pytest.raises(ValueError, match=r"\[controller\] kp: the dynamic plant needs joint gains"):
        qpbench.run(problem, "daqp-native", plant="dynamic", duration=0.05)
