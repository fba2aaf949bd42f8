"""The harness's own checks of every step, its deadline and cold/warm keys (docs/harness.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import qpsolvers

import qpbench
from qpbench.backends.base import Backend, Status, StepResult
from qpbench.sim.checks import primal_residual
from qpbench.sim.harness import run
from qpbench.sim.metrics import CHECK_KEYS, deadline_metrics, longest_run
from qpbench.sim.safety import warnings_of
from oracles import ExactQP

SHORT = 0.05  # s: 50 ticks


def exact_x(inst) -> np.ndarray:
    """The instance's solution by the harness tests' exact backend (a reference to perturb)."""
    return ExactQP().solve(inst, 0.0).x.copy()


class OverTheBox(Backend):
    """Claims "solved" with a qdot 0.01 rad/s beyond the upper box bound of joint 1 (no x).

    Its rows are tasks (the box alone is claimed), so that the residual is the box's.
    """

    name = "test-over-the-box"
    claims_equalities = False

    def solve(self, inst, dt):
        qdot = np.zeros(inst.nq)
        qdot[0] = inst.ub[0] + 0.01
        return StepResult(qdot=qdot, status=Status.SOLVED, solve_time_us=1.0)


class OffTheRows(Backend):
    """Claims "solved" with the exact qdot and a psi off ``K psi = vec(I)`` by 1e-3."""

    name = "test-off-the-rows"

    def solve(self, inst, dt):
        x = exact_x(inst)
        x[inst.nq :] += 1e-3
        return StepResult(qdot=x[: inst.nq].copy(), status=Status.SOLVED, solve_time_us=1.0, x=x)


class OffTheRowsAsTasks(OffTheRows):
    """The same answer from a backend whose rows are tasks: only its box is claimed."""

    name = "test-off-the-rows-tasks"
    claims_equalities = False


class Honest(OverTheBox):
    """The same command, reported inaccurate: not the solver's lie."""

    name = "test-honest"

    def solve(self, inst, dt):
        return dataclasses.replace(super().solve(inst, dt), status=Status.INACCURATE)


def test_a_solved_step_beyond_the_box_is_flagged_counted_and_warned(sinusoid):
    summary = run(sinusoid, OverTheBox(), plant="kinematic", duration=SHORT).summary
    assert summary["unverified_steps"] == summary["ticks"]
    assert summary["unverified_first_s"] == 0.0
    assert summary["solved_residual_max"] == pytest.approx(0.01, rel=1e-9)
    assert summary["check_tolerance"] == OverTheBox().accuracy
    assert summary["unchecked_steps"] == 0
    lines = [n.text for n in warnings_of(summary) if "reported solved" in n.text]
    assert len(lines) == 1 and f"{summary['ticks']} ticks reported solved" in lines[0]


def test_an_honest_inaccurate_step_is_not_flagged(sinusoid):
    summary = run(sinusoid, Honest(), plant="kinematic", duration=SHORT).summary
    assert summary["unverified_steps"] == 0 and summary["solved_residual_max"] is None


def test_equalities_are_checked_where_the_backend_claims_them(sinusoid):
    claimed = run(sinusoid, OffTheRows(), plant="kinematic", duration=SHORT).summary
    assert claimed["unverified_steps"] == claimed["ticks"]
    assert claimed["solved_residual_max"] > 1e-4
    tasks = run(sinusoid, OffTheRowsAsTasks(), plant="kinematic", duration=SHORT).summary
    assert tasks["unverified_steps"] == 0 and tasks["solved_residual_max"] < 1e-9


def test_the_residual_is_qpsolvers_primal_residual(sinusoid):
    inst = sinusoid.instance(sinusoid.q0, 0.0)
    x = exact_x(inst) + np.linspace(-1e-3, 2e-3, inst.n)
    solution = qpsolvers.Solution(
        qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b, lb=inst.lb, ub=inst.ub)
    )
    solution.x, solution.found = x, True
    assert primal_residual(inst, x[: inst.nq], x) == pytest.approx(solution.primal_residual())


def test_without_x_the_rows_of_qdot_alone_are_checked(sinusoid):
    inst = sinusoid.instance(sinusoid.q0, 0.0)
    qdot = exact_x(inst)[: inst.nq] + 1e-3
    own = ~np.any(inst.A[:, inst.nq :], axis=1)
    expected = np.abs(inst.A[own, : inst.nq] @ qdot - inst.b[own]).max()
    assert own.sum() == 5  # the tip and the projected RCM rows; psi's rows need psi
    assert primal_residual(inst, qdot, None) == pytest.approx(max(expected, 0.0))
    assert primal_residual(inst, qdot, None, equalities=False) == 0.0  # inside the box


def test_a_real_solver_passes_its_own_check_and_verify_off_gives_null_keys(sinusoid):
    checked = run(sinusoid, "daqp-native", plant="kinematic", duration=SHORT).summary
    assert checked["unverified_steps"] == 0 and checked["unchecked_steps"] == 0
    assert checked["solved_residual_max"] < checked["check_tolerance"]
    off = run(sinusoid, "daqp-native", plant="kinematic", duration=SHORT, verify=False).summary
    assert all(off[key] is None for key in CHECK_KEYS)


def test_deadline_keys_count_the_ticks_beyond_the_budget(sinusoid):
    every = run(sinusoid, "daqp-native", plant="kinematic", duration=SHORT, budget_us=1e-9).summary
    assert every["deadline_us"] == 1e-9
    assert every["deadline_misses"] == every["ticks"] and every["deadline_miss_pct"] == 100.0
    assert every["deadline_miss_run_max"] == every["ticks"]
    none = run(sinusoid, "daqp-native", plant="kinematic", duration=SHORT, budget_us=1e12).summary
    assert none["deadline_misses"] == 0 and none["deadline_miss_run_max"] == 0
    default = run(sinusoid, "daqp-native", plant="kinematic", duration=SHORT).summary
    assert default["deadline_us"] == pytest.approx(sinusoid.dt * 1e6)


def test_longest_run_and_share_of_a_known_series():
    tick_us = np.array([5.0, 20, 30, 1, 40, 50, 60, 2, np.nan, 11])
    keys = deadline_metrics(tick_us, 10.0)
    assert keys["deadline_misses"] == 6 and keys["deadline_miss_pct"] == 60.0
    assert keys["deadline_miss_run_max"] == 3
    assert longest_run(np.zeros(4, bool)) == 0 and longest_run(np.ones(4, bool)) == 4


def test_the_first_solve_is_reported_apart_from_the_warm_ones(sinusoid):
    result = run(sinusoid, "daqp-native", plant="kinematic", duration=SHORT)
    solve = result.series["solve_us"]
    assert result.summary["solve_first_us"] == solve[0]
    assert result.summary["tick_first_us"] == result.series["tick_us"][0]
    assert result.summary["solve_warm_us_median"] == float(np.median(solve[1:]))


def test_a_replay_has_no_deadline_or_check(sinusoid):
    from qpbench.sim.harness import replay
    from qpbench.sim.plants import make_plant

    commands = np.zeros((20, sinusoid.nq))
    summary = replay(sinusoid, make_plant("kinematic", sinusoid), commands).summary
    assert summary["deadline_misses"] is None and summary["unverified_steps"] is None


def test_every_backend_keeps_the_instance_it_solved(sinusoid):
    backend = qpbench.backend("daqp-native")
    backend.reset(sinusoid, sinusoid.q0.copy())
    step, _ = backend.tick(sinusoid, sinusoid.q0, 0.0, sinusoid.dt)
    inst = backend.last_instance
    assert inst is not None and primal_residual(inst, step.qdot, step.x) < 1e-9
    backend.tick(sinusoid, np.full(sinusoid.nq, np.nan), 0.0, sinusoid.dt)
    assert backend.last_instance is None


def test_the_batched_residuals_are_the_per_step_ones(problems_by_formulation):
    from qpbench.sim.checks import StepChecker

    for formulation in ("paper", "projected", "soft", "condensed"):
        problem = problems_by_formulation[formulation]
        rng = np.random.default_rng(5)
        steps = []
        for t in (0.0, 0.1, 0.2):
            inst = problem.instance(problem.q0 + rng.normal(0, 0.01, problem.nq), t)
            x = rng.normal(0, 0.3, inst.n)  # any x: beyond the box here and there
            steps.append((inst, StepResult(x[: inst.nq].copy(), Status.SOLVED, 1.0, x=x)))
        out = np.full(len(steps), np.nan)
        checker = StepChecker(out, batch=2)  # one full batch, one flushed at the end
        for k, (inst, step) in enumerate(steps):
            checker.add(k, inst, step)
        checker.flush()
        expected = [primal_residual(inst, step.qdot, step.x) for inst, step in steps]
        assert out == pytest.approx(expected, rel=1e-12), formulation
