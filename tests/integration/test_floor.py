"""Plant floors (qpbench.experiments.floor): replays, the stiff plant, the verdicts, the suite."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from qpbench.experiments import blame, floor
from qpbench.sim import harness
from qpbench.backends.base import Backend, Status, StepResult
from qpbench.cli import cli
from qpbench.sim.stiff_plant import STIFF_KP, StiffPlant, damped_gains, inner_steps, joint_inertia
from qpbench.sim.plant import KinematicPlant, MujocoPlant, build_model
from qpbench.model.paths import problems_dir
from qpbench.model.loading import load_problem
from qpbench.experiments.stress import folder

SAFE = {
    "safe": True,
    "rcm_max_mm": 0.01,
    "rcm_breach_s": 0.0,
    "held_ticks": 0,
    "limit_violations": 0,
}
UNSAFE = {
    "safe": False,
    "rcm_max_mm": 46.0,
    "rcm_breach_s": 3.9,
    "held_ticks": 0,
    "limit_violations": 0,
}
HELD = {
    "safe": False,
    "rcm_max_mm": 0.03,
    "rcm_breach_s": 0.0,
    "held_ticks": 3147,
    "limit_violations": 0,
}


class Drift(Backend):
    """A deliberately bad controller: a constant shoulder velocity, whatever the trocar."""

    name = "test-drift"

    def solve(self, inst, dt):
        return StepResult(
            qdot=np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]),
            status=Status.SOLVED,
            solve_time_us=0.0,
        )


def early_disturbance(tmp_path):
    """``problems/disturbance.toml`` with its 5 N step from 0.1 s and its sinusoid from 0.3 s.

    The shipped one starts at 1 s, after the short runs of these tests.
    """
    text = (problems_dir() / "disturbance.toml").read_text()
    text = text.replace("step_start = 1.0", "step_start = 0.1").replace(
        "sine_start = 2.0", "sine_start = 0.3"
    )
    assert "step_start = 0.1" in text and "sine_start = 0.3" in text
    path = tmp_path / "disturbance_early.toml"
    path.write_text(text)
    return path


def stress_cli(out, scenario, solvers, duration, *extra):
    """``qpbench stress`` of ``scenario`` in ``projected``, one job: its arguments and result."""
    args = [
        "stress",
        "--solvers",
        solvers,
        "--scenarios",
        str(scenario),
        "--formulations",
        "projected",
        "--duration",
        duration,
        "--jobs",
        "1",
        "--out",
        str(out),
        *extra,
    ]
    return args, CliRunner().invoke(cli, args, catch_exceptions=False)


def test_replaying_a_kinematic_run_gives_it_back_bit_for_bit():
    problem = load_problem("sinusoid")
    run = harness.run(problem, "daqp-native", plant="kinematic", duration=0.3)
    again = harness.replay(problem, KinematicPlant(problem), run.series["qdot_cmd"])
    for key in ("q", "qdot", "tip", "wrist", "rcm_error_mm", "tip_error_mm"):
        assert np.array_equal(again.series[key], run.series[key]), key
    assert again.summary["rcm_max_mm"] == run.summary["rcm_max_mm"]
    assert again.summary["plant"] == "kinematic" and again.summary["held_ticks"] == 0


def test_replaying_a_dynamic_run_with_a_disturbance_gives_it_back_bit_for_bit(tmp_path):
    problem = load_problem(early_disturbance(tmp_path))
    run = harness.run(problem, "daqp-native", plant="dynamic", duration=0.3)
    again = harness.replay(problem, MujocoPlant(problem), run.series["qdot_cmd"])
    assert run.summary["rcm_max_mm"] > 1.0  # the force acts
    assert np.array_equal(again.series["q"], run.series["q"])
    assert np.array_equal(again.series["torque_saturated"], run.series["torque_saturated"])


def test_perfect_tracking_drops_the_dynamic_effects_and_keeps_the_sensor():
    for name, kept in (("disturbance", None), ("payload", None), ("noise", "sensor")):
        problem = floor.perfect_tracking(load_problem(name))
        assert (
            "disturbance" not in problem.file_sections
            and "model_error" not in problem.file_sections
        )
        assert kept is None or problem.file_sections[kept] == load_problem(name).file_sections[kept]
        KinematicPlant(
            problem
        )  # accepted: the kinematic plant refuses [disturbance] and [model_error]
    with pytest.raises(ValueError, match="only the dynamic and stiff"):
        KinematicPlant(load_problem("disturbance"))


def test_stiff_gains_give_the_damping_ratio_on_each_joint():
    problem = load_problem("sinusoid")
    inertia = joint_inertia(build_model(problem.robot_file, 5e-4), problem.q0)
    kp, kd = damped_gains(inertia, STIFF_KP, 0.7)
    zeta = kd / (2.0 * np.sqrt(kp * np.diag(inertia)))
    np.testing.assert_allclose(zeta, 0.7, rtol=1e-12)
    assert np.all(kp == 5000.0) and np.all(np.linalg.eigvalsh(inertia) > 0)


def _spectral_radius(inertia, kp, kd, h):
    """Largest eigenvalue modulus of the held impedance law on the joint errors.

    M e'' = -K e - K_D e', the force held over a step h, under MuJoCo's semi-implicit Euler
    (velocity first, then position).
    """
    n = inertia.shape[0]
    a = np.linalg.solve(inertia, np.hstack([-np.diag(kp), -np.diag(kd)]))
    velocity = np.hstack([np.zeros((n, n)), np.eye(n)]) + h * a
    position = np.hstack([np.eye(n), np.zeros((n, n))]) + h * velocity
    return max(abs(np.linalg.eigvals(np.vstack([position, velocity]))))


def test_the_stiff_plant_steps_fast_enough_for_its_gains_and_1_ms_would_not():
    problem = load_problem("sinusoid")
    inertia = joint_inertia(build_model(problem.robot_file, 5e-4), problem.q0)
    kp, kd = damped_gains(inertia, STIFF_KP, 0.7)
    n = inner_steps(problem.dt, inertia, kp, kd)
    assert n == StiffPlant(problem).inner_steps > 1
    assert _spectral_radius(inertia, kp, kd, problem.dt / n) < 1.0
    assert (
        _spectral_radius(inertia, kp, kd, problem.dt) > 1.0
    )  # 5000 Nm/rad under a 1 ms hold diverges
    table_kp, table_kd = MujocoPlant(problem).kp, MujocoPlant(problem).kd
    assert (
        _spectral_radius(inertia, table_kp, table_kd, problem.dt / 2) < 1.0
    )  # the dynamic plant's 0.5 ms


def test_the_stiff_plant_with_table_i_gains_is_the_dynamic_plant(tmp_path):
    """Only the gains make the stiff plant stiffer: its inner rate with Table I's gains changes
    next to nothing."""
    problem = load_problem(early_disturbance(tmp_path))
    commands = harness.run(problem, "daqp-native", plant="dynamic", duration=0.5).series["qdot_cmd"]
    nominal = MujocoPlant(problem)
    dynamic = harness.replay(problem, nominal, commands).summary["rcm_max_mm"]
    inner = harness.replay(
        problem, StiffPlant(problem, kp=nominal.kp, kd=nominal.kd), commands
    ).summary["rcm_max_mm"]
    stiff = harness.replay(problem, StiffPlant(problem), commands).summary["rcm_max_mm"]
    assert dynamic > 10.0 and inner == pytest.approx(dynamic, rel=5e-3)
    assert (
        stiff > 10.0
    )  # the dynamic run's commands hold its corrections: on a stiff robot they overshoot


def test_a_plant_limited_run_keeps_the_trocar_on_the_kinematic_plant(tmp_path):
    problem = load_problem(early_disturbance(tmp_path))
    run = harness.run(problem, "daqp-native", plant="dynamic", duration=0.6).summary
    record = floor.floor(problem, "daqp-native", 0.6, floor.FloorSettings(closed_loop=True))
    assert not run["safe"] and run["rcm_max_mm"] > 20.0
    assert record["kinematic"]["safe"] and record["kinematic"]["rcm_max_mm"] < 0.01
    assert (
        record["dynamic_replay"]["rcm_max_mm"] > run["rcm_max_mm"]
    )  # open loop: no correction at all
    assert record["stiff_replay"]["safe"] and record["stiff_closed_loop"]["safe"]
    assert record["stiff"]["kp"] == [STIFF_KP] * 7 and record["stiff"]["inner_steps"] > 1
    assert blame.verdict(run, record) == "plant"
    assert "safe on the kinematic plant" in blame.reason(run, record)


def test_a_drifting_controller_is_the_controllers_fault():
    problem = load_problem("sinusoid")
    run = harness.run(problem, Drift(), plant="dynamic", duration=0.3).summary
    record = floor.floor(problem, Drift(), 0.3)
    assert (
        not run["safe"]
        and not record["kinematic"]["safe"]
        and record["kinematic"]["rcm_breach_s"] > 0.0
    )
    assert blame.verdict(run, record) == "controller"
    assert blame.reason(run, record).startswith("unsafe on the kinematic plant too: RCM max")


def test_the_verdict_rule_on_hand_built_summaries():
    plant_floor = {"kinematic": SAFE, "dynamic_replay": UNSAFE, "stiff_replay": SAFE}
    assert blame.verdict(SAFE, None) == "safe"
    assert blame.verdict(UNSAFE, plant_floor) == "plant"
    assert blame.verdict(UNSAFE, {"kinematic": UNSAFE}) == "controller"
    assert blame.verdict(HELD, {"kinematic": HELD}) == "controller"  # holds on a perfect robot too
    assert (
        blame.verdict(HELD, plant_floor) == "plant"
    )  # holds only where the plant took it off the trocar
    assert blame.verdict(UNSAFE, None) is None and blame.verdict(UNSAFE, {"error": "boom"}) is None
    assert (
        blame.verdict({"error": "crash"}, plant_floor) is None
        and blame.verdict(None, plant_floor) is None
    )
    assert "3147 held ticks" in blame.reason(HELD, {"kinematic": HELD})


@pytest.mark.parametrize(
    ("verdicts", "unsafe", "label"),
    [
        (["safe", "safe"], 0, "safe"),
        (["plant", "plant"], 2, "plant-limited"),
        (
            ["plant", "controller"],
            2,
            "plant-limited",
        ),  # the best controllers are held back by the plant
        (["controller", "controller"], 2, "controller"),
        (
            ["safe", "controller"],
            1,
            "controller",
        ),  # fast on projected: lex keeps the trocar, the others do not
        (["safe", "plant"], 1, "mixed"),  # one controller handles the plant that another cannot
        (["plant", None], 2, "unclassified"),
    ],
)
def test_scenario_labels(verdicts, unsafe, label):
    assert blame.scenario_label(verdicts, unsafe) == label


def test_scenario_summary_floors_are_the_best_plant_limited_run():
    runs = [
        {**UNSAFE, "backend": "a", "rcm_max_mm": 46.0},
        {**UNSAFE, "backend": "b", "rcm_max_mm": 50.0},
        {**HELD, "backend": "c"},
    ]
    records = {
        "a": {
            "kinematic": {**SAFE, "rcm_max_mm": 0.002},
            "dynamic_replay": {**UNSAFE, "rcm_max_mm": 106.0},
            "stiff_replay": {**SAFE, "rcm_max_mm": 0.7},
            "stiff": {"kp": [5000.0] * 7},
        },
        "b": {
            "kinematic": {**SAFE, "rcm_max_mm": 0.001},
            "dynamic_replay": {**UNSAFE, "rcm_max_mm": 90.0},
            "stiff_replay": {**SAFE, "rcm_max_mm": 0.9},
        },
        "c": {"kinematic": HELD, "dynamic_replay": UNSAFE, "stiff_replay": UNSAFE},
    }
    summary = blame.scenario_summary(runs, records)
    assert summary["label"] == "plant-limited" and summary["counts"] == {
        "safe": 0,
        "controller": 1,
        "plant": 2,
    }
    assert summary["floors"] == {
        "dynamic": 46.0,
        "kinematic": 0.001,
        "dynamic_replay": 90.0,
        "stiff_replay": 0.7,
        "stiff_closed_loop": None,
    }
    assert summary["floor_runs"] == ["a", "b"] and summary["runs"]["c"]["verdict"] == "controller"
    assert summary["headline"].startswith(
        "Plant-limited: no backend is safe, and 2 of the 3 unsafe runs"
    )
    assert "5000 Nm/rad" in summary["headline"]


def test_a_controllers_floors_leave_out_a_robot_held_still():
    """Floors of a controller-limited scenario: over the runs that breached the trocar only."""
    runs = [
        {**UNSAFE, "backend": "moved", "rcm_max_mm": 24.0, "rcm_safety_mm": 1.0},
        {**HELD, "backend": "still", "rcm_max_mm": 4e-14, "rcm_safety_mm": 1.0},
    ]
    records = {
        "moved": {"kinematic": {**UNSAFE, "rcm_max_mm": 20.0}},
        "still": {"kinematic": {**HELD, "rcm_max_mm": 4e-14}},
    }
    summary = blame.scenario_summary(runs, records)
    assert summary["label"] == "controller" and summary["floor_runs"] == ["moved"]
    assert summary["floors"]["dynamic"] == 24.0 and summary["floors"]["kinematic"] == 20.0


def test_stress_marks_a_disturbance_plant_limited_and_resumes(tmp_path):
    out, scenario = tmp_path / "stress", early_disturbance(tmp_path)
    args, result = stress_cli(out, scenario, "daqp-native", "0.6")
    assert result.exit_code == 0, result.output
    assert "floor 1/1 disturbance_early-projected: daqp-native: kinematic RCM max" in result.output
    suite = json.loads((out / "floor.json").read_text())["projected"]["disturbance_early"]
    assert suite["label"] == "plant-limited" and suite["runs"]["daqp-native"]["verdict"] == "plant"
    assert suite["floors"]["kinematic"] < 0.01 < 1.0 < suite["floors"]["dynamic"]
    assert suite["floors"]["stiff_replay"] < 1.0
    table = json.loads((out / "stress.json").read_text())
    assert table["projected"]["disturbance_early"]["daqp-native"]["verdict"] == "plant"
    text = (out / "stress.md").read_text()
    assert (
        "UNSAFE** (plant)" in text
        and "| disturbance_early | **plant-limited** | 1 / 0 of 1 |" in text
    )
    compare_folder = folder(out, str(scenario), "projected")
    page = (compare_folder / "report.html").read_text()
    assert "Plant or controller: plant-limited" in page and "Stale" not in page
    record = json.loads((compare_folder / "floor" / "daqp-native.json").read_text())
    assert record["config"]["floor"] == {
        "stiffness": STIFF_KP,
        "damping_ratio": 0.7,
        "closed_loop": False,
    }
    assert (
        floor.pending(compare_folder, floor.FloorSettings()) == []
    )  # recorded: a second call does nothing
    assert (
        len(floor.pending(compare_folder, floor.FloorSettings(stiffness=1000.0))) == 1
    )  # other settings: redo
    again = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert again.exit_code == 0 and "floor 1/1" not in again.output


def test_an_interrupted_floor_pool_keeps_its_records_and_resumes(tmp_path):
    out, scenario = tmp_path / "stress", early_disturbance(tmp_path)
    _, result = stress_cli(out, scenario, "daqp-native,osqp-native", "0.3", "--no-floor")
    assert result.exit_code == 0, result.output
    compare_folder = folder(out, str(scenario), "projected")
    assert len(floor.pending(compare_folder, floor.FloorSettings())) == 2  # --no-floor: none yet

    def interrupt(label, done, total, record):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        floor.compute([compare_folder], jobs=2, progress=interrupt)
    assert len(list((compare_folder / "floor").glob("*.json"))) == 1  # the first one, written whole
    assert not list(compare_folder.rglob(".*.tmp"))
    left = floor.pending(compare_folder, floor.FloorSettings())
    assert len(left) == 1
    assert [r["backend"] for r in floor.compute([compare_folder])] == [left[0].backend]
    assert json.loads((compare_folder / "floor.json").read_text())["label"] == "plant-limited"
