"""Plant effects of issue 12 and the stress scenarios.

[disturbance], [sensor], [model_error], torque saturation.

Keys: every bad value is one ScenarioError naming the file and the key.
Effects: each is checked in closed loop against a property that can fail
(the force changes the motion only from its start, the controller never
sees it; the controller's q is within the encoder's error of MuJoCo's; the
simulated model is heavier and has friction while the feedforward keeps
the nominal one).  Scenarios: each stresses what its comment says.
"""

from __future__ import annotations

import math
import re
import shutil
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

import qpbench
from qpbench.backends.base import Backend
from qpbench.model.effects import Disturbance, Sensor
from qpbench.sim.harness import simulate
from qpbench.model.paths import problems_dir
from qpbench.experiments.catalog import STRESS_SCENARIOS
from qpbench.sim.plant import TIP_BODY, KinematicPlant, MujocoPlant, build_model

STRESS = STRESS_SCENARIOS  # the catalog's list: one place names the stress scenarios
SINUSOID = (problems_dir() / "sinusoid.toml").read_text()


@pytest.fixture()
def scenario_dir(tmp_path):
    shutil.copytree(problems_dir() / "robots", tmp_path / "robots")
    return tmp_path


BAD_KEYS = [
    (
        "[disturbance]\nstep_force = [1.0, 2.0]",
        r"\[disturbance\] step_force: expected a list of 3 numbers",
    ),
    ("[disturbance]\nstep_start = -1.0", r"\[disturbance\] step_start: must be non-negative"),
    (
        "[disturbance]\nstep_start = 2.0\nstep_end = 1.0",
        r"\[disturbance\] step_end: must be after step_start",
    ),
    ("[disturbance]\nsine_frequency = 0", r"\[disturbance\] sine_frequency: must be positive"),
    (
        "[disturbance]\nsine_amplitude = [0.0, 1.0, 0.0]",
        r"\[disturbance\] sine_frequency: required",
    ),
    (
        '[disturbance]\nsine_amplitude = "big"',
        r"\[disturbance\] sine_amplitude: expected a list of 3",
    ),
    ('[disturbance]\nbody = "nowhere"', r"\[disturbance\] body: the robot has no body 'nowhere'"),
    ("[disturbance]\npush = 1.0", r"unknown key \[disturbance\] 'push'"),
    ("[sensor]\nnoise_std = -1e-4", r"\[sensor\] noise_std: must be non-negative"),
    ('[sensor]\nquantization = "fine"', r"\[sensor\] quantization: expected a finite number"),
    ("[sensor]\nseed = 1.5", r"\[sensor\] seed: expected an integer"),
    ("[sensor]\nseed = -2", r"\[sensor\] seed: must be non-negative"),
    ("[model_error]\ntool_mass = -0.5", r"\[model_error\] tool_mass: must be non-negative"),
    (
        "[model_error]\nfriction = [1.0, 2.0]",
        r"\[model_error\] friction: expected one number or a list of 7",
    ),
    (
        "[model_error]\ndamping = [0.1, 0.1, 0.1, -0.1, 0.1, 0.1, 0.1]",
        r"\[model_error\] damping: every entry must be non-negative",
    ),
    ("[model_error]\nfriction = true", r"\[model_error\] friction: expected a finite number"),
    ("[model_error]\ndamping = -1", r"\[model_error\] damping: must be non-negative"),
]


@pytest.mark.parametrize("section,message", BAD_KEYS, ids=[m for _, m in BAD_KEYS])
def test_a_bad_effect_key_is_one_error_naming_file_and_key(scenario_dir, section, message):
    path = scenario_dir / "variant.toml"
    path.write_text(SINUSOID + "\n" + section + "\n")
    with pytest.raises(qpbench.ScenarioError, match=message) as info:
        qpbench.load_problem(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("name", ["disturbance", "payload"])
def test_the_kinematic_plant_refuses_what_only_mujoco_simulates(name):
    section = "disturbance" if name == "disturbance" else "model_error"
    with pytest.raises(
        ValueError,
        match=rf"{name}.toml: \[{section}\] \w+: only the dynamic .*not the kinematic plant",
    ):
        qpbench.run(name, "daqp-native", plant="kinematic", duration=0.01)


def test_every_stress_scenario_loads_with_a_documented_header():
    for name in STRESS:
        text = (problems_dir() / f"{name}.toml").read_text()
        assert text.startswith("# Stress:"), name
        problem = qpbench.load_problem(name)
        assert (
            problem.duration == 5.0
            and problem.robot.name == "lwr4"
            and problem.formulation == "projected"
        )


class Spy(Backend):
    """An exact backend (DAQP) that records every instance it is given."""

    name = "spy"

    def __init__(self) -> None:
        super().__init__()
        self.inner, self.seen = qpbench.backend("daqp-native"), []

    def reset(self, problem, q):
        self.inner.reset(problem, q)

    def solve(self, inst, dt):
        self.seen.append((inst.t, inst.q_state.copy(), inst.qp_data().copy()))
        return self.inner.step(inst, dt)


def without(problem, section):
    return replace(problem, file_sections={**problem.file_sections, section: {}})


# ---- [disturbance]


def test_the_force_is_the_documented_step_plus_sinusoid():
    d = Disturbance(
        step_force=(5.0, 0.0, 0.0),
        step_start=1.0,
        step_end=2.0,
        sine_amplitude=(0.0, 3.0, 0.0),
        sine_frequency=2.0,
        sine_start=1.5,
    )
    assert np.array_equal(d.force(0.999), np.zeros(3))
    assert np.array_equal(d.force(1.0), [5.0, 0.0, 0.0])
    assert np.allclose(d.force(1.625), [5.0, 3.0 * math.sin(2 * math.pi * 2.0 * 0.125), 0.0])
    assert np.allclose(d.force(2.0), [0.0, 3.0 * math.sin(2 * math.pi), 0.0])


def test_disturbance_moves_the_plant_from_its_start_only_and_the_controller_never_reads_it():
    problem = qpbench.load_problem("disturbance")
    n, start = 1100, 1000  # the step starts at t = 1 s: applied in period 1000, seen at tick 1001
    nominal, spy = without(problem, "disturbance"), Spy()
    rec, _ = simulate(problem, spy, MujocoPlant(problem), n)
    free, _ = simulate(nominal, Spy(), MujocoPlant(nominal), n)
    assert np.array_equal(rec.state[: start + 1], free.state[: start + 1])
    assert not np.array_equal(rec.q[start + 1], free.q[start + 1])
    push = (rec.tip[-1] - free.tip[-1]) @ np.array([1.0, 0.0, 0.0])  # the 5 N step is along +x
    assert push > 1e-4, "the tip must give way along the force"
    # What the backend received is exactly problem (22) of the undisturbed problem at the recorded
    # q.
    for k in (0, start, start + 50, n - 1):
        t, q, data = spy.seen[k]
        assert t == k * problem.dt and np.array_equal(q, rec.q[k])
        assert np.array_equal(data, nominal.instance(rec.q[k], t).qp_data())


def test_the_force_is_set_in_xfrc_applied_of_the_tip_for_its_period():
    problem = qpbench.load_problem("disturbance")
    plant = MujocoPlant(problem)
    plant.reset(problem.q0)
    body = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, TIP_BODY)
    for k in range(3):
        plant.apply(np.zeros(problem.nq))
        assert np.array_equal(
            plant.data.xfrc_applied[body, :3], plant.disturbance.force(k * problem.dt)
        )
    assert np.count_nonzero(plant.data.xfrc_applied[np.arange(plant.model.nbody) != body]) == 0


# ---- [sensor]


def test_the_sensor_quantizes_and_adds_noise_of_the_given_std():
    q = np.linspace(-1.0, 1.0, 7)
    quantized = Sensor(quantization=1e-3).measure(q)
    assert (
        np.allclose(quantized / 1e-3, np.round(quantized / 1e-3))
        and np.abs(quantized - q).max() <= 0.5e-3 + 1e-15
    )
    sensor = Sensor(noise_std=1e-4, seed=3)
    errors = np.array([sensor.measure(q) - q for _ in range(2000)])
    assert abs(errors.std() / 1e-4 - 1.0) < 0.05 and abs(errors.mean()) < 1e-5
    sensor.reset()
    assert np.array_equal(sensor.measure(q) - q, errors[0])


def test_the_controller_reads_the_encoders_and_the_record_keeps_the_true_q():
    problem = qpbench.load_problem("noise")
    spec = problem.file_sections["sensor"]
    runs = []
    for _ in range(2):
        spy = Spy()
        rec, _ = simulate(problem, spy, MujocoPlant(problem), 300)
        runs.append((rec, spy))
    (rec, spy), (again, _) = runs
    measured = np.array([q for _, q, _ in spy.seen])
    error = np.abs(measured - rec.q)
    assert error.max() <= spec["quantization"] / 2 + 6 * spec["noise_std"]
    assert error.max() > spec["noise_std"], "the controller must not read the true q"
    assert np.array_equal(rec.state, again.state), "same sensor seed, same run"
    # Without noise the identical plant reads the true q: the measurement is all that differs.
    plant = MujocoPlant(without(problem, "sensor"))
    q = rec.q[0]
    assert plant.measure(q) is q


# ---- [model_error]


def test_the_true_model_is_heavier_and_has_friction_while_the_feedforward_is_nominal():
    problem = qpbench.load_problem("payload")
    plant = MujocoPlant(problem)
    nominal = build_model(problem.robot_file, 5e-4)
    tip = mujoco.mj_name2id(nominal, mujoco.mjtObj.mjOBJ_BODY, TIP_BODY)
    spec = problem.file_sections["model_error"]
    assert plant.model.body_mass[tip] - nominal.body_mass[tip] == pytest.approx(spec["tool_mass"])
    assert np.all(plant.model.dof_frictionloss == spec["friction"]) and np.all(
        plant.model.dof_damping == spec["damping"]
    )
    assert (
        np.array_equal(plant._ff_model.body_mass, nominal.body_mass)
        and not nominal.dof_frictionloss.any()
    )
    # The first period's torque from rest (no impedance term yet) is the nominal M qdd_ref + bias at
    # q0.
    plant.reset(problem.q0)
    command = np.full(problem.nq, 1e-3)
    expected = {}
    for name, model in (("nominal", nominal), ("true", plant.model)):
        data = mujoco.MjData(model)
        data.qpos[:] = problem.q0
        mujoco.mj_forward(model, data)
        tau = np.zeros(problem.nq)
        mujoco.mj_mulM(model, data, tau, command / problem.dt)
        expected[name] = tau + data.qfrc_bias
    plant.apply(command)
    assert not plant.saturated
    assert np.allclose(plant.data.ctrl, expected["nominal"], rtol=0, atol=1e-12)
    assert not np.allclose(plant.data.ctrl, expected["true"], rtol=0, atol=1e-3)


def test_a_model_error_degrades_joint_tracking():
    payload = qpbench.load_problem("payload")
    errors = []
    for problem in (without(payload, "model_error"), payload):
        plant = MujocoPlant(problem)
        plant.reset(problem.q0)
        worst = 0.0
        for k in range(500):
            plant.apply(np.full(problem.nq, 0.05 * math.sin(2 * math.pi * k / 500)))
            worst = max(worst, float(np.abs(plant.q_ref - plant.q).max()))
        errors.append(worst)
    assert errors[1] > 10 * errors[0]


# ---- torque saturation


def test_torques_saturate_under_a_large_command_and_not_nominally(sinusoid):
    rec, _ = simulate(sinusoid, qpbench.backend("daqp-native"), MujocoPlant(sinusoid), 300)
    assert rec.torque_saturated.dtype == bool and not rec.torque_saturated.any()
    plant = MujocoPlant(sinusoid)
    plant.reset(sinusoid.q0)
    plant.apply(sinusoid.qd_max)  # full speed from rest in one period: far beyond the effort limits
    assert plant.saturated
    lo, hi = plant._tau_min, plant._tau_max
    assert np.any((plant.data.ctrl == lo) | (plant.data.ctrl == hi))
    kinematic = KinematicPlant(sinusoid)
    kinematic.reset(sinusoid.q0)
    kinematic.apply(sinusoid.qd_max)
    assert kinematic.saturated is False


# ---- the stress scenarios' own properties


def test_fast_makes_the_velocity_box_bind_or_22_infeasible():
    r = qpbench.run("fast", "daqp-native", plant="kinematic", duration=1.0)
    problem = qpbench.load_problem("fast")
    at_limit = (np.abs(r.series["qdot_cmd"]) >= 0.999 * problem.qd_max).any(axis=1)
    stressed = at_limit | (r.series["status"] == 2)
    assert stressed.mean() > 0.3 and r.summary["failures"] > 0


def test_start_moving_asks_for_motion_at_t0():
    problem = qpbench.load_problem("start_moving")
    speed = np.linalg.norm(problem.target(0.0)[1])
    assert speed == pytest.approx(2 * math.pi * 0.03 * 0.2, rel=1e-9)


def test_near_limit_starts_within_a_few_degrees_of_a_joint_limit():
    problem = qpbench.load_problem("near_limit")
    margin = np.minimum(problem.q0 - problem.q_min, problem.q_max - problem.q0)
    assert 0.0 < margin.min() < math.radians(5.0)


def test_singular_drives_the_manipulability_well_below_the_nominal_run():
    low = qpbench.run("singular", "daqp-native", plant="kinematic", duration=2.5).summary["mu_min"]
    nominal = qpbench.run("sinusoid", "daqp-native", plant="kinematic", duration=2.5).summary[
        "mu_min"
    ]
    assert low < 0.4 * nominal


def test_unreachable_is_infeasible_within_its_window_and_solved_outside_it():
    r = qpbench.run("unreachable", "daqp-native", plant="kinematic")
    t, failed = r.series["t"], r.series["status"] == 2
    assert failed[(t > 2.0) & (t < 2.8)].all(), "the target sits out of reach from 2 s to 2.5 s"
    assert not failed[(t < 1.0) | (t > 3.6)].any()
    assert all("infeasible" in reason for _, reason in r.failures)


def test_every_stress_scenario_runs_in_closed_loop():
    for name in STRESS:
        r = qpbench.run(name, "daqp-native", duration=0.05)
        assert r.summary["ticks"] == 50 and np.isfinite(r.series["q"]).all(), name


def test_the_effects_are_documented():
    text = (
        Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"
    ).read_text()  # a checkout's docs (not installed)
    for key in (
        "step_force",
        "step_start",
        "step_end",
        "sine_amplitude",
        "sine_frequency",
        "sine_start",
        "noise_std",
        "quantization",
        "tool_mass",
        "friction",
        "damping",
        *STRESS,
    ):
        assert re.search(rf"`{key}`", text), key
