"""Any number of joints: a 6-joint and an 8-joint arm run through problem (22) and the closed loop.

The arms are the LWR4+ with its last joint fixed (6 joints: the roll about the
shaft is gone, 6 >= 5 task rows) and with an extra revolute base joint (8
joints), from ``tests/data``.  Every size must come from the model.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import qpbench
from qpbench.model.paths import problems_dir

DATA = Path(__file__).resolve().parents[1] / "data"
Q0 = [0.3, -0.25, -0.3, 1.45, 0.2, -1.3, 0.0]
GAINS = {
    "kp": [80.0, 120.0, 60.0, 30.0, 20.0, 10.0, 10.0],
    "kd": [6.0, 10.0, 5.0, 3.0, 2.0, 1.0, 1.0],
}
ARMS = {
    6: ("lwr4_6dof_tool.urdf", Q0[:6], {k: v[:6] for k, v in GAINS.items()}),
    8: ("lwr4_8dof_tool.urdf", [0.0, *Q0], {k: [v[0], *v] for k, v in GAINS.items()}),
}


def scenario(tmp_path: Path, nq: int) -> Path:
    """The default sinusoid on the ``nq``-joint arm, written next to nothing.

    The robot is given by absolute path.
    """
    urdf, q0, gains = ARMS[nq]
    text = (problems_dir() / "sinusoid.toml").read_text()
    lines = [line for line in text.splitlines() if not line.startswith(("robot =", "q0 ="))]
    text = "\n".join([f'robot = "{DATA / urdf}"', f"q0 = {q0}", *lines])
    text += f"\n[controller]\nkp = {gains['kp']}\nkd = {gains['kd']}\n"
    path = tmp_path / f"arm{nq}.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("nq", sorted(ARMS))
def test_problem_sizes_come_from_the_model(tmp_path, nq):
    problem = qpbench.load_problem(scenario(tmp_path, nq))
    assert problem.nq == nq and problem.q_min.shape == (nq,)
    for formulation, n in (("paper", nq + 9), ("projected", nq + 9), ("condensed", nq)):
        inst = problem.with_formulation(formulation).instance(problem.q0, 0.0)
        assert inst.n == n and inst.nq == nq and inst.J.shape == (3, nq)
        assert inst.n_rcm == (3 if formulation == "paper" else 2)


@pytest.mark.parametrize("nq", sorted(ARMS))
@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
def test_arm_tracks_in_closed_loop(tmp_path, nq, plant):
    result = qpbench.run(scenario(tmp_path, nq), "daqp-native", plant=plant, duration=0.5)
    s = result.summary
    assert s["failures"] == 0 and s["limit_violations"] == 0
    assert result.series["q"].shape == (500, nq)
    assert s["tip_max_mm"] < 0.1 and s["rcm_max_mm"] < 0.1, s


def test_q0_of_the_wrong_length_names_the_joint_count(tmp_path):
    path = scenario(tmp_path, 6)
    path.write_text(path.read_text().replace(f"q0 = {Q0[:6]}", f"q0 = {Q0}"))
    with pytest.raises(
        qpbench.ScenarioError,
        match=r"q0: expected a list of 6 numbers \(one per joint of lwr4_6dof_tool\)",
    ):
        qpbench.load_problem(path)


def test_nullspace_and_neural_backends_run_on_six_joints(tmp_path):
    problem = qpbench.load_problem(scenario(tmp_path, 6))
    for name in ("nullspace", "vprnn", "proxsuite-native", "osqp-native"):
        s = qpbench.run(problem, name, plant="kinematic", duration=0.2).summary
        assert s["failures"] == 0 and s["tip_max_mm"] < 0.5, (name, s)


def test_frames_of_the_scenario_override_the_robot_data(tmp_path):
    path = scenario(tmp_path, 8)
    path.write_text(path.read_text() + '\n[frames]\ntip = "no_such_frame"\n')
    with pytest.raises(
        qpbench.ScenarioError,
        match=r"\[frames\] tip: lwr4_8dof_tool.urdf has no frame 'no_such_frame'",
    ):
        qpbench.load_problem(path)
