"""The closed-loop harness: plants, loop, failures, metrics (docs/harness.md)."""

from __future__ import annotations

import json
import math
from dataclasses import fields

import mujoco
import numpy as np
import pytest

import qpbench
from qpbench.backends.base import Backend, Status, StepResult
from qpbench.sim.harness import (
    COMMAND_LIMIT,
    _checked,
    _refusal,
    baseline_mu_mean,
    run,
    simulate,
    without_manipulability,
)
from qpbench.sim.series import SERIES_KEYS
from qpbench.sim.metrics import (
    ID_KEYS,
    METRIC_KEYS,
    TIMING_KEYS,
    convergence_index,
    mu_gain_pct,
    with_mu_gain,
)
from qpbench.model.scenario import physics_steps
from qpbench.sim.plant import KinematicPlant, MujocoPlant
from qpbench.sim.plants import make_plant
from qpbench.model.problem import Problem
from qpbench.model.instance import SingularConfiguration
from qpbench.experiments.stress import STRESS_SCENARIOS

from oracles import ExactQP

SHORT = 0.5  # s, for runs that only need to complete


class Raising(Backend):
    """Raises every ``period``-th tick, solves exactly otherwise."""

    name = "test-raising"

    def __init__(self, period: int = 1) -> None:
        super().__init__()
        self.period, self.ticks, self.exact = period, 0, ExactQP()

    def solve(self, inst, dt):
        self.ticks += 1
        if self.ticks % self.period == 0:
            raise RuntimeError("injected solver crash")
        return self.exact.solve(inst, dt)


class NaNBackend(Backend):
    """Claims success with a NaN command."""

    name = "test-nan"

    def solve(self, inst, dt):
        return StepResult(qdot=np.full(7, np.nan), status=Status.SOLVED, solve_time_us=1.0)


class Huge(Backend):
    """A finite but absurd command flagged only inaccurate (seen from a solver on `paper`)."""

    name = "test-huge"

    def solve(self, inst, dt):
        return StepResult(qdot=np.full(7, 1e119), status=Status.INACCURATE, solve_time_us=1.0)


class NaNBypass(NaNBackend):
    """Overrides ``step`` itself, so only the harness stands between NaN and the plant."""

    name = "test-nan-bypass"

    def step(self, inst, dt):
        return self.solve(inst, dt)


class StepRaises(Raising):
    """Overrides ``step`` itself and raises from it."""

    name = "test-step-raises"

    def step(self, inst, dt):
        return self.solve(inst, dt)


class Constant(Backend):
    """Commands a fixed qdot whatever the instance."""

    name = "test-constant"

    def __init__(self, qdot: np.ndarray) -> None:
        super().__init__()
        self.qdot = np.asarray(qdot, dtype=float)

    def solve(self, inst, dt):
        return StepResult(qdot=self.qdot.copy(), status=Status.SOLVED, solve_time_us=0.0)


class Ramp(Backend):
    """Commands ``values[k]`` on one joint at tick k (zero on the others), whatever the instance."""

    name = "test-ramp"

    def __init__(self, values: np.ndarray, joint: int) -> None:
        super().__init__()
        self.values, self.joint, self.k = np.asarray(values, dtype=float), joint, 0

    def reset(self, problem, q) -> None:
        super().reset(problem, q)
        self.k = 0

    def solve(self, inst, dt):
        qdot = np.zeros(inst.q_state.shape[0])
        qdot[self.joint] = self.values[min(self.k, self.values.size - 1)]
        self.k += 1
        return StepResult(qdot=qdot, status=Status.SOLVED, solve_time_us=0.0)


def finite_series(result) -> bool:
    return all(
        np.all(np.isfinite(result.series[key])) for key in ("q", "qdot", "qdot_cmd", "tip", "X_d")
    )


def non_timing(summary: dict) -> dict:
    return {key: value for key, value in summary.items() if key not in TIMING_KEYS}


# --- plants -------------------------------------------------------------------


def test_kinematic_plant_integrates_exactly(sinusoid):
    plant = KinematicPlant(sinusoid)
    plant.reset(sinusoid.q0)
    qdot = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 1.0])
    for _ in range(100):
        plant.apply(qdot)
    np.testing.assert_allclose(plant.q, sinusoid.q0 + 100 * sinusoid.dt * qdot, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(plant.qdot, qdot)


@pytest.mark.parametrize("plant_name", ["kinematic", "dynamic"])
def test_mujoco_tip_and_wrist_match_casadi(sinusoid, plant_name):
    """MuJoCo's tool_tip/wrist bodies at its own state = the CasADi kinematics of (3) at that q."""
    plant = make_plant(plant_name, sinusoid)
    plant.reset(sinusoid.q0)
    rng = np.random.default_rng(7)
    for _ in range(5):
        for _ in range(40):
            plant.apply(rng.uniform(-0.5, 0.5, 7))
        kin = sinusoid.kinematics(plant.q.copy(), sinusoid.rcm)
        np.testing.assert_allclose(plant.tip, kin["tip"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(plant.wrist, kin["wrist"], rtol=0, atol=1e-9)


def test_dynamic_plant_holds_against_gravity(sinusoid):
    """qdot = 0 for 1 s: the feedforward cancels gravity, the arm does not sag."""
    plant = MujocoPlant(sinusoid)
    plant.reset(sinusoid.q0)
    for _ in range(1000):
        plant.apply(np.zeros(7))
    np.testing.assert_allclose(plant.q, sinusoid.q0, rtol=0, atol=1e-9)


def test_dynamic_plant_tracks_a_velocity_ramp(sinusoid):
    """A smooth command is followed: joint velocity and angle match the reference.

    Measured: 8e-5 rad/s and 2e-5 rad after 0.4 s at constant speed (the
    torque is held over the 1 ms period while the bias changes).
    """
    plant = MujocoPlant(sinusoid)
    plant.reset(sinusoid.q0)
    direction = np.array([0.1, -0.1, 0.2, 0.1, -0.2, 0.2, 0.3])
    q_expected = sinusoid.q0.copy()
    previous = np.zeros(7)
    for k in range(500):
        qdot = direction * min(1.0, k / 100)
        plant.apply(qdot)
        q_expected += 0.5 * sinusoid.dt * (previous + qdot)  # the first-order hold's trapezoid
        previous = qdot
    np.testing.assert_allclose(plant.qdot, previous, rtol=0, atol=5e-4)
    np.testing.assert_allclose(plant.q, q_expected, rtol=0, atol=1e-4)


def test_dynamic_plant_torque_is_the_documented_law(sinusoid):
    """tau = M qdd_ref + bias + K_N2 (q_ref - q) + K_D2 (qd_ref - qd), clipped.

    Recomputed in numpy.
    """
    plant = MujocoPlant(sinusoid)
    plant.reset(sinusoid.q0)
    first, second = (
        np.full(7, 0.3),
        np.array([0.1, -0.2, 0.3, -40.0, 0.2, -0.1, 0.05]),
    )  # joint 4 saturates
    for _ in range(3):
        plant.apply(first)
    q, qd, q_ref, qd_ref = (
        plant.q.copy(),
        plant.qdot.copy(),
        plant.q_ref.copy(),
        plant.qd_ref.copy(),
    )
    M = np.zeros((7, 7))
    mujoco.mj_fullM(plant.model, plant.data, M)
    tau = (
        M @ ((second - qd_ref) / sinusoid.dt)
        + plant.data.qfrc_bias
        + plant.kp * (q_ref - q)
        + plant.kd * (qd_ref - qd)
    )
    lo, hi = plant.model.jnt_actfrcrange.T
    plant.apply(second)
    np.testing.assert_allclose(plant.data.ctrl, np.clip(tau, lo, hi), rtol=1e-12, atol=1e-9)
    assert plant.data.ctrl[3] == lo[3]
    np.testing.assert_allclose(
        plant.q_ref, q_ref + 0.5 * sinusoid.dt * (qd_ref + second), rtol=0, atol=1e-15
    )
    np.testing.assert_array_equal(plant.qd_ref, second)


def test_read_state_and_body_positions_are_mujocos(sinusoid):
    plant = MujocoPlant(sinusoid)
    plant.reset(sinusoid.q0)
    state, rows = np.zeros(14), []
    for k in range(30):
        plant.apply(np.full(7, 0.2 * np.sin(k)))
        rows.append((plant.q.copy(), plant.tip.copy(), plant.wrist.copy()))
    plant.read_state(state)
    np.testing.assert_array_equal(state, np.concatenate([plant.q, plant.qdot]))
    tip, wrist = plant.body_positions(np.array([q for q, _, _ in rows]))
    np.testing.assert_array_equal(tip, [t for _, t, _ in rows])
    np.testing.assert_array_equal(wrist, [w for _, _, w in rows])
    np.testing.assert_array_equal(
        state, np.concatenate([plant.q, plant.qdot])
    )  # the plant's state is untouched


def test_physics_step_must_divide_the_period():
    assert physics_steps(1e-3, 5e-4) == 2
    assert physics_steps(1e-3, 1e-3) == 1
    with pytest.raises(ValueError, match="physics_dt"):
        physics_steps(1e-3, 3e-4)
    with pytest.raises(ValueError, match="physics_dt"):
        physics_steps(2e-3, 2e-3)


def test_plant_gains_come_from_the_scenario(sinusoid):
    plant = MujocoPlant(sinusoid)
    np.testing.assert_array_equal(plant.kp, sinusoid.file_sections["controller"]["kp"])
    np.testing.assert_array_equal(plant.kd, sinusoid.file_sections["controller"]["kd"])
    assert plant.model.opt.timestep == sinusoid.file_sections["controller"]["physics_dt"]
    with pytest.raises(ValueError, match="kp"):
        MujocoPlant(sinusoid, kp=np.ones(6))


# --- the loop and its metrics ---------------------------------------------------


@pytest.mark.parametrize("plant, bound_mm", [("kinematic", 0.1), ("dynamic", 1.0)])
def test_exact_qp_tracks_the_sinusoid(sinusoid, plant, bound_mm):
    result = run(sinusoid, ExactQP(), plant=plant, duration=3.0)
    s = result.summary
    assert s["convergence_time_s"] is not None
    assert s["tip_rms_steady_mm"] < bound_mm and s["rcm_rms_steady_mm"] < bound_mm
    assert s["tip_max_steady_mm"] < bound_mm and s["rcm_max_steady_mm"] < bound_mm
    assert s["failures"] == 0 and s["first_failure"] is None and s["limit_violations"] == 0
    assert 0.25 < s["mu_mean"] < 0.4 and s["mu_min"] <= s["mu_mean"]


def test_summary_has_the_documented_keys_in_plain_json(sinusoid):
    result = run(sinusoid, ExactQP(), plant="kinematic", duration=0.2)
    assert set(result.summary) == set(METRIC_KEYS) | set(ID_KEYS)
    json.dumps(result.summary, allow_nan=False)
    for value in result.summary.values():
        assert value is None or type(value) in (str, int, float, bool)
    n = result.summary["ticks"]
    assert n == 200
    for key in (
        "t",
        "q",
        "qdot",
        "qdot_cmd",
        "tip",
        "X_d",
        "tip_error_mm",
        "rcm_error_mm",
        "mu",
        "solve_us",
    ):
        assert len(result.series[key]) == n, key
    for key in ("tick_us", "status"):
        assert len(result.series[key]) == n, key
    assert list(result.series) == [*SERIES_KEYS, "tip_error_mm", "rcm_error_mm"]
    assert all(values.flags.c_contiguous for values in result.series.values())
    assert np.all(result.series["plant_us"] > 0.0)


@pytest.mark.parametrize("plant_class", [KinematicPlant, MujocoPlant])
def test_recorded_state_and_positions_are_the_plants_own(sinusoid, plant_class):
    """q, qdot, tip and wrist of each tick are what the plant held then.

    tip, wrist computed after the loop.
    """

    class Watched(plant_class):
        def apply(self, qdot_cmd):
            seen.append(np.concatenate([self.q, self.qdot, self.tip, self.wrist, qdot_cmd]))
            super().apply(qdot_cmd)

    seen: list[np.ndarray] = []
    rec, failures = simulate(sinusoid, ExactQP(), Watched(sinusoid), 150)
    seen_rows = np.array(seen)
    assert not failures and len(seen_rows) == 150
    for key, columns in (("q", slice(0, 7)), ("qdot", slice(7, 14)), ("tip", slice(14, 17)),
                         ("wrist", slice(17, 20)), ("qdot_cmd", slice(20, 27))):  # fmt: skip
        np.testing.assert_array_equal(getattr(rec, key), seen_rows[:, columns], err_msg=key)
    np.testing.assert_array_equal(rec.t, [k * sinusoid.dt for k in range(150)])
    np.testing.assert_array_equal(rec.X_d, [sinusoid.target(t)[0] for t in rec.t])
    assert np.ptp(rec.tip, axis=0).max() > 1e-5  # the robot moved


def test_command_check_fast_path_agrees_with_numpy(sinusoid):
    bound = COMMAND_LIMIT * sinusoid.qd_max
    over = bound.copy()
    over[2] = np.nextafter(bound[2], np.inf)
    nan, inf = bound.copy(), -bound.copy()
    nan[0], inf[6] = np.nan, -np.inf
    for qdot in (
        bound.copy(),
        -bound,
        np.zeros(7),
        over,
        nan,
        inf,
        np.zeros(6),
        np.zeros((7, 1)),
        list(bound),
    ):
        step = StepResult(qdot=qdot, status=Status.INACCURATE, solve_time_us=3.0)
        fast, slow = _checked(step, bound, bound.tolist()), _refusal(step, bound)
        assert (fast.ok, fast.reason, fast.solve_time_us) == (
            slow.ok,
            slow.reason,
            slow.solve_time_us,
        ), qdot
    assert _checked(
        StepResult(qdot=bound.copy(), status=Status.SOLVED, solve_time_us=1.0),
        bound,
        bound.tolist(),
    ).ok
    over_step = StepResult(qdot=over, status=Status.SOLVED, solve_time_us=1.0)
    assert "joint 3" in _checked(over_step, bound, bound.tolist()).reason


def test_metrics_are_the_series_statistics(sinusoid):
    """Summary values recomputed independently from the series (E_rcm from CasADi's (2))."""
    result = run(sinusoid, ExactQP(), plant="dynamic", duration=0.3)
    s, x = result.summary, result.series
    for k in (0, 150, 299):
        kin = sinusoid.kinematics(x["q"][k], sinusoid.rcm)
        assert x["rcm_error_mm"][k] == pytest.approx(1e3 * np.linalg.norm(kin["E_rcm"]), abs=1e-9)
        assert x["tip_error_mm"][k] == pytest.approx(
            1e3 * np.linalg.norm(kin["tip"] - sinusoid.target(x["t"][k])[0])
        )
    assert s["tip_rms_mm"] == pytest.approx(math.sqrt(np.mean(x["tip_error_mm"] ** 2)))
    assert s["rcm_max_mm"] == pytest.approx(x["rcm_error_mm"].max())
    assert s["tip_final_mm"] == x["tip_error_mm"][-1]
    assert s["mu_mean"] == pytest.approx(x["mu"].mean())
    assert s["solve_us_median"] == pytest.approx(np.median(x["solve_us"]))
    assert s["tick_us_p99"] == pytest.approx(np.percentile(x["tick_us"], 99))
    assert np.all(x["tick_us"] >= x["solve_us"])


def test_convergence_index():
    ok = np.array([False, True, False, True, True])
    assert convergence_index(ok, np.ones(5, bool)) == 3
    assert convergence_index(ok, np.array([True, True, True, False, True])) == 4
    assert convergence_index(np.ones(3, bool)) == 0
    assert convergence_index(np.array([True, False])) is None


def test_offset_start_converges_at_the_rate_k1():
    """Kinematic loop, exact QP: |E_end| decays by (1 - k1 dt) per tick.

    So it crosses 1 mm on time.
    """
    result = run("sinusoid_offset", ExactQP(), plant="kinematic", duration=1.0)
    s = result.summary
    problem = qpbench.load_problem("sinusoid_offset")
    e0 = s["tip_max_mm"]
    assert e0 == pytest.approx(result.series["tip_error_mm"][0]) and e0 > 5.0
    assert result.series["rcm_error_mm"][0] > 3.0
    ticks = math.log(e0 / 1.0) / -math.log(1 - problem.weights["k1"] * problem.dt)
    assert s["convergence_time_s"] == pytest.approx(
        math.ceil(ticks) * problem.dt, abs=2 * problem.dt
    )
    assert s["tip_rms_steady_mm"] < 1.0 and s["rcm_max_steady_mm"] < 1.0


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
def test_random_initial_configuration_converges(plant):
    result = run("sinusoid_random", ExactQP(), plant=plant, duration=2.0, seed=3)
    s = result.summary
    problem = qpbench.load_problem("sinusoid_random", seed=3)
    np.testing.assert_allclose(result.series["q"][0], problem.q0)
    assert s["tip_max_mm"] > 10.0
    assert s["convergence_time_s"] is not None and s["convergence_time_s"] < 1.5
    assert s["failures"] == 0


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
def test_same_seed_same_summary(plant):
    first = run("sinusoid_random", ExactQP(), plant=plant, duration=0.3, seed=5)
    again = run("sinusoid_random", ExactQP(), plant=plant, duration=0.3, seed=5)
    other = run("sinusoid_random", ExactQP(), plant=plant, duration=0.3, seed=6)
    assert non_timing(first.summary) == non_timing(again.summary)
    np.testing.assert_array_equal(first.series["q"], again.series["q"])
    assert first.summary["tip_max_mm"] != other.summary["tip_max_mm"]


def test_mu_gain_against_the_h0_zero_run(sinusoid):
    calls: list[float] = []
    result = run(
        sinusoid,
        ExactQP(),
        plant="kinematic",
        duration=0.3,
        mu_baseline=True,
        progress=calls.append,
    )
    baseline = run(without_manipulability(sinusoid), ExactQP(), plant="kinematic", duration=0.3)
    expected = 100.0 * (result.summary["mu_mean"] / baseline.summary["mu_mean"] - 1.0)
    assert result.summary["mu_gain_pct"] == pytest.approx(expected, rel=1e-12)
    assert result.summary["mu_gain_pct"] > 0.0  # h0 > 0 raises mu
    assert run(sinusoid, ExactQP(), plant="kinematic", duration=0.01).summary["mu_gain_pct"] is None
    assert calls == sorted(calls) and calls[0] == 0.0 and calls[-1] == 1.0 and 0.5 in calls


def test_mu_baseline_run_alone_gives_the_same_summary(sinusoid):
    """``baseline_mu_mean`` + ``with_mu_gain`` = ``run(mu_baseline=True)``.

    The former is how ``compare`` runs it in parallel.
    """
    combined = run(sinusoid, ExactQP(), plant="dynamic", duration=0.2, mu_baseline=True).summary
    alone = run(sinusoid, ExactQP(), plant="dynamic", duration=0.2).summary
    baseline = baseline_mu_mean(sinusoid, ExactQP(), plant="dynamic", duration=0.2)
    assert alone["mu_gain_pct"] is None and combined["mu_gain_pct"] > 0.0
    assert (
        baseline
        == run(without_manipulability(sinusoid), ExactQP(), plant="dynamic", duration=0.2).summary[
            "mu_mean"
        ]
    )
    merged = with_mu_gain(alone, baseline)
    assert list(merged) == list(combined) and non_timing(merged) == non_timing(combined)
    assert baseline_mu_mean(
        sinusoid, "nullspace", plant="kinematic", duration=0.01
    ) == pytest.approx(
        run(
            without_manipulability(sinusoid), "nullspace", plant="kinematic", duration=0.01
        ).summary["mu_mean"],
        rel=1e-12,
    )
    assert (
        mu_gain_pct(None, 0.3) is None
        and mu_gain_pct(0.3, None) is None
        and mu_gain_pct(0.3, 0.0) is None
    )
    assert mu_gain_pct(0.33, 0.3) == pytest.approx(10.0)


def test_velocity_limit_violations_are_counted(sinusoid):
    """Joint 7 commanded 10 % over its velocity limit on every tick.

    Kinematic: measured = commanded.
    """
    qdot = np.zeros(7)
    qdot[6] = 1.1 * sinusoid.qd_max[6]
    s = run(sinusoid, Constant(qdot), plant="kinematic", duration=0.2).summary
    assert s["command_violations"] == 200  # the controller's, from tick 0
    assert s["command_violation_first_s"] == 0.0
    assert s["measured_violations"] == 199  # every tick after the first (the robot starts at rest)
    assert s["limit_violations"] == 200 and s["safe"] is False
    assert s["command_excess_max"] == pytest.approx(0.1 * sinusoid.qd_max[6])
    assert s["measured_excess_max"] == pytest.approx(0.1 * sinusoid.qd_max[6])
    assert s["measured_excess_pct"] == pytest.approx(10.0)
    assert s["accel_violations"] == 1 and s["accel_violation_first_s"] == 0.0  # the step from rest


def test_the_dynamic_plants_overshoot_is_not_the_controllers(sinusoid):
    """Joint 6 ramped at its acceleration limit to its velocity limit: MuJoCo's speed overshoots
    the limit by 1.1e-4 rad/s (0.003 %) on 56 ticks from t = 0.544 s, within the 1 % tolerance:
    no violation, the plant's excess reported."""
    ramp = np.minimum(np.arange(1, 601) * sinusoid.qdd_max[5] * sinusoid.dt, sinusoid.qd_max[5])
    s = run(sinusoid, Ramp(ramp, joint=5), plant="dynamic", duration=0.6).summary
    assert s["command_violations"] == 0 and s["accel_violations"] == 0
    assert s["measured_excess_max"] > 0.0 and s["measured_excess_pct"] < 1.0
    assert s["measured_violations"] == 0 and s["limit_violations"] == 0


# --- failures -------------------------------------------------------------------


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
@pytest.mark.parametrize(
    "backend, reason",
    [
        (Raising(), "injected solver crash"),
        (NaNBackend(), "non-finite"),
        (NaNBypass(), "non-finite"),
        (Huge(), "10x the velocity limit"),
        (StepRaises(), "tick raised RuntimeError"),
    ],
)
def test_failing_backend_holds_and_is_reported(sinusoid, plant, backend, reason):
    result = run(sinusoid, backend, plant=plant, duration=0.2)
    s = result.summary
    assert s["failures"] == s["ticks"] == 200
    assert reason in s["first_failure"] and "t = 0.000 s" in s["first_failure"]
    assert np.all(result.series["status"] == 2) and finite_series(result)
    np.testing.assert_allclose(
        result.series["q"], np.tile(sinusoid.q0, (200, 1)), rtol=0, atol=1e-9
    )
    assert s["tip_final_mm"] > 1.0  # the target moved on without the robot


def test_intermittent_failures_do_not_stop_the_run(sinusoid):
    result = run(sinusoid, Raising(period=10), plant="dynamic", duration=0.5)
    s = result.summary
    assert s["failures"] == 50 and np.count_nonzero(result.series["status"] == 2) == 50
    assert s["first_failure"].startswith("RuntimeError: injected solver crash (t = 0.009 s)")
    assert [t for t, _ in result.failures][:2] == pytest.approx([0.009, 0.019])
    assert finite_series(result) and s["tip_max_mm"] < 1.0


class SingularAfter(Problem):
    """The sinusoid, whose instance raises after ``t = 0.1 s``."""

    def instance(self, q, t, qdot_prev=None):
        if t > 0.1:
            raise SingularConfiguration("injected singularity")
        return super().instance(q, t, qdot_prev)


def test_instance_error_is_a_failed_tick(sinusoid):
    problem = SingularAfter(
        **{f.name: getattr(sinusoid, f.name) for f in fields(sinusoid) if f.init}
    )
    result = run(problem, ExactQP(), plant="dynamic", duration=0.2)
    s = result.summary
    assert s["failures"] == 99
    assert s["first_failure"].startswith("instance: SingularConfiguration: injected singularity")
    assert (
        np.all(np.isnan(result.series["mu"][101:])) and np.isfinite(result.series["mu"][:101]).all()
    )
    assert s["mu_mean"] == pytest.approx(np.mean(result.series["mu"][:101]))
    assert finite_series(result)


def test_bad_arguments_are_named(sinusoid):
    with pytest.raises(ValueError, match="plant"):
        run(sinusoid, ExactQP(), plant="hydraulic", duration=0.1)
    with pytest.raises(ValueError, match="duration"):
        run(sinusoid, ExactQP(), duration=1e-5)
    with pytest.raises(ValueError, match="backend"):
        run(sinusoid, "no-such-backend", duration=0.1)


# --- every available backend, every formulation -------------------------------------

BACKEND_NAMES = qpbench.registry().names()


def test_backends_are_available():
    assert BACKEND_NAMES, f"no backend available: {qpbench.registry().unavailable}"


@pytest.mark.parametrize("formulation", qpbench.FORMULATIONS)
@pytest.mark.parametrize("name", BACKEND_NAMES)
def test_every_backend_completes_the_sinusoid(problems_by_formulation, name, formulation):
    refusal = qpbench.registry().factory(name).refusal(formulation)
    if refusal:  # vfi and the backends of equality tasks: a one-line error (docs/backends.md)
        with pytest.raises(ValueError, match=f"backend '{name}' does not solve formulation"):
            run(problems_by_formulation[formulation], name, plant="dynamic", duration=SHORT)
        return
    result = run(problems_by_formulation[formulation], name, plant="dynamic", duration=SHORT)
    s = result.summary
    assert finite_series(result) and s["backend"] and s["formulation"] == formulation
    failed_ticks = int(np.count_nonzero(result.series["status"] == 2))
    assert s["failures"] == failed_ticks == len(result.failures)
    assert (s["first_failure"] is None) == (failed_ticks == 0)
    json.dumps(s, allow_nan=False)
    if formulation in ("soft", "vfi") and name in (
        "rnn",
        "rnn-shared",
    ):  # w_tip in W: forward Euler refuses (docs/backends.md)
        assert s["failures"] == s["ticks"] and "forward Euler would need" in s["first_failure"]
    elif formulation != "paper":  # well posed: nothing may fail on the sinusoid
        assert s["failures"] == 0, s["first_failure"]


@pytest.mark.parametrize("name", qpbench.list_problems())
def test_every_shipped_scenario_runs(name):
    assert {"sinusoid", "circle", "sinusoid_offset", "sinusoid_random"} <= set(
        qpbench.list_problems()
    )
    result = run(name, ExactQP(), plant="dynamic", duration=0.3)
    assert result.summary["problem"] == name and finite_series(result)
    if (
        name not in STRESS_SCENARIOS
    ):  # a stress scenario may make (22) infeasible: that is what it stresses
        assert result.summary["failures"] == 0
