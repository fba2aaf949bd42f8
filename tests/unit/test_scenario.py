"""Scenario validation: every malformed file names the file and the key."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

import qpbench
from qpbench.model.paths import problems_dir


@pytest.fixture()
def scenario_dir(tmp_path):
    """A copy of problems/ in which a test may edit a scenario."""
    shutil.copytree(problems_dir() / "robots", tmp_path / "robots")
    return tmp_path


def write_variant(scenario_dir, old, new):
    text = (problems_dir() / "sinusoid.toml").read_text()
    assert re.search(old, text, flags=re.M), old
    path = scenario_dir / "variant.toml"
    path.write_text(re.sub(old, new, text, count=1, flags=re.M))
    return path


BAD_VARIANTS = [
    ("unknown top-level key", r"^dt = 0.001", "dt = 0.001\nspeed = 3", r"unknown key 'speed'"),
    ("unknown key in a table", r"^h0 = 0.1", "h0 = 0.1\nh9 = 1.0", r"unknown key \[weights\] 'h9'"),
    ("wrong type", r"^duration = 10.0", 'duration = "long"', r"duration: expected a finite number"),
    ("non-positive gain", r"^k1 = 5.0", "k1 = -5.0", r"\[weights\] k1: must be positive"),
    ("zero gain", r"^k2 = 5.0", "k2 = 0", r"\[weights\] k2: must be positive"),
    ("q0 of wrong length", r"^q0 = .*$", "q0 = [0.1, 0.2]", r"q0: expected a list of 7 numbers"),
    (
        "q0 outside the limits",
        r"^q0 = .*$",
        "q0 = [0.3, -0.25, -0.3, 2.5, 0.2, -1.3, 0.0]",
        r"q0: joint 4 at 2.5000 rad is outside",
    ),
    (
        "trocar not on the shaft",
        r"^insertion = 0.12",
        "point = [0.0, 0.0, 0.0]",
        r"\[trocar\] point: not between the wrist and the tool tip",
    ),
    (
        "trocar beyond the wrist",
        r"^insertion = 0.12",
        "insertion = 0.9",
        r"\[trocar\] insertion: must be shorter than the shaft",
    ),
    ("missing key", r"^h4 = 30.0\n", "", r"\[weights\] h4: missing required key"),
    (
        "unknown formulation",
        r'^formulation = "projected"',
        'formulation = "magic"',
        r"formulation: 'magic' is not one of",
    ),
    (
        "unknown trajectory",
        r'^type = "sinusoid"',
        'type = "spiral"',
        r"\[trajectory\] type: 'spiral' is not one of",
    ),
    (
        "alpha * dt above 1",
        r"^alpha = 10.0",
        "alpha = 2000.0",
        r"\[weights\] alpha: alpha \* dt must be <= 1",
    ),
    ("not TOML", r"^\[weights\]", "[weights", r"not valid TOML"),
    ("missing robot file", r"^robot = .*$", 'robot = "robots/none.urdf"', r"robot: no such file"),
    ("boolean is not a number", r"^dt = 0.001", "dt = true", r"dt: expected a finite number"),
    (
        "negative measured tolerance",
        r"^\[weights\]",
        "[safety]\nmeasured_limit_pct = -1\n\n[weights]",
        r"\[safety\] measured_limit_pct: must be non-negative",
    ),
]


@pytest.mark.parametrize(
    "old,new,message", [v[1:] for v in BAD_VARIANTS], ids=[v[0] for v in BAD_VARIANTS]
)
def test_bad_scenario_is_a_clear_error(scenario_dir, old, new, message):
    path = write_variant(scenario_dir, old, new)
    with pytest.raises(qpbench.ScenarioError, match=message) as info:
        qpbench.load_problem(path)
    assert str(path) in str(info.value)


def test_unknown_problem_name_lists_the_available_ones():
    with pytest.raises(qpbench.ScenarioError, match="unknown problem 'nope'.*sinusoid"):
        qpbench.load_problem("nope")


def test_missing_file():
    with pytest.raises(qpbench.ScenarioError, match="no such scenario file"):
        qpbench.load_problem("/does/not/exist.toml")


def test_unknown_formulation_argument():
    with pytest.raises(ValueError, match="unknown formulation 'x'"):
        qpbench.load_problem("sinusoid", formulation="x")


def test_default_scenario_meets_the_paper_task(sinusoid):
    """At start the tool passes the trocar with >= 8 cm inside; sinusoid >= 2 cm, >= 10 s, 1 ms."""
    out = sinusoid.kinematics(sinusoid.q0, sinusoid.rcm)
    assert np.linalg.norm(out["E_rcm"]) < 1e-12
    assert np.linalg.norm(out["tip"] - sinusoid.rcm) >= 0.08
    assert np.linalg.norm(sinusoid.rcm - out["wrist"]) > 0.0
    assert (
        sinusoid.trajectory.kind == "sinusoid"
        and np.max(np.abs(sinusoid.trajectory.amplitude)) >= 0.02
    )
    assert sinusoid.duration >= 10 and sinusoid.dt == 0.001
    assert sinusoid.weights == {
        "h0": 0.1,
        "h1": 10.0,
        "h2": 50.0,
        "h3": 30.0,
        "h4": 30.0,
        "k1": 5.0,
        "k2": 5.0,
        "alpha": 10.0,
        "w_tip": 1e7,
    }  # w_tip: formulation soft's, unused by (22)
    X_d, Xd_dot = sinusoid.target(0.0)
    np.testing.assert_allclose(X_d, out["tip"], atol=1e-12)
    tip_below = all(sinusoid.target(t)[0][2] < sinusoid.rcm[2] for t in np.linspace(0, 10, 101))
    assert tip_below


def test_trajectory_derivative_matches_finite_differences():
    for name in qpbench.list_problems():
        problem = qpbench.load_problem(name)
        for t in (0.0, 1.7, 6.2):
            eps = 1e-6
            fd = (problem.target(t + eps)[0] - problem.target(t - eps)[0]) / (2 * eps)
            np.testing.assert_allclose(problem.target(t)[1], fd, atol=1e-8)


def test_circle_passes_through_the_start_and_has_its_radius():
    problem = qpbench.load_problem("circle")
    start = problem.kinematics(problem.q0, problem.rcm)["tip"]
    period = 1.0 / problem.trajectory.frequency
    points = np.array([problem.target(t)[0] for t in np.linspace(0, period, 200, endpoint=False)])
    np.testing.assert_allclose(points[0], start, atol=1e-12)
    centre = points.mean(axis=0)
    np.testing.assert_allclose(
        np.linalg.norm(points - centre, axis=1), problem.trajectory.radius, atol=1e-9
    )


def test_the_safety_thresholds_reach_the_summary(scenario_dir):
    """``[safety] measured_limit_pct`` (default 1 %) is the measured state's tolerance, recorded
    in the summary."""
    assert qpbench.load_problem("sinusoid").file_sections["safety"]["measured_limit_pct"] == 1.0
    path = write_variant(
        scenario_dir, r"^\[weights\]", "[safety]\nmeasured_limit_pct = 5\ntip_mm = 2.0\n\n[weights]"
    )
    summary = qpbench.run(path, "nullspace", plant="kinematic", duration=0.01).summary
    assert summary["measured_limit_pct"] == 5.0 and summary["tip_safety_mm"] == 2.0
