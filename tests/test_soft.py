"""Formulation ``soft`` and the acceleration bounds (docs/problem.md, "soft").

``soft`` must be feasible where ``projected`` is not (a tip out of reach
within the box), keep the RCM rows exact there, and converge to
``projected`` as its tip weight grows where ``projected`` is feasible and no
bound is active.  The acceleration bounds must be the formula of
:func:`qpbench.qp.acceleration_box` in the compiled graph, and the closed
loop must feed them the previous command.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import qpsolvers

import qpbench
from qpbench.qp import acceleration_box

#: |qdot_soft - qdot_projected| per unit of 1 / w_tip (rad/s), the bound the docs state: the slack trades
#: the tip rows against the other terms of (21), whose gradient is of order h1 |qdot| + h2 |J^T v_d|.
SOFT_GAP_PER_INVERSE_WEIGHT = 5e4


def fast_problem(formulation: str, **changes):
    """The nominal sinusoid made 2.5 times larger and 15 times faster (the tip outruns the velocity box)."""
    problem = qpbench.load_problem("sinusoid", formulation=formulation)
    trajectory = replace(problem.trajectory, amplitude=np.array([0.04, 0.03, 0.0]), frequency=1.5)
    return replace(problem, trajectory=trajectory, **changes)


def test_acceleration_box_intersects_and_never_crosses():
    lo, hi = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    prev = np.array([0.0, 3.0, -3.0])  # inside, above and below the box
    lo2, hi2 = acceleration_box(lo, hi, prev, np.full(3, 10.0), 0.01, xp=np)
    np.testing.assert_array_equal(lo2, [-0.1, 1.0, -1.0])
    np.testing.assert_array_equal(hi2, [0.1, 1.0, -1.0])
    same = acceleration_box(lo, hi, prev, np.full(3, np.inf), 0.01, xp=np)
    np.testing.assert_array_equal(same[0], lo)
    np.testing.assert_array_equal(same[1], hi)


def test_compiled_box_has_the_acceleration_bounds_from_the_previous_command():
    problem = qpbench.load_problem("sinusoid", formulation="soft")
    assert problem.accelerations_bounded and np.isfinite(problem.qdd_max).all()
    prev = np.linspace(-0.5, 0.5, problem.nq)
    inst = problem.instance(problem.q0, 0.3, prev)
    lo, hi = acceleration_box(*problem.box(problem.q0), prev, problem.qdd_max, problem.dt, xp=np)
    np.testing.assert_allclose(inst.lb[: problem.nq], lo, rtol=0, atol=1e-15)
    np.testing.assert_allclose(inst.ub[: problem.nq], hi, rtol=0, atol=1e-15)
    assert np.all(np.isinf(inst.lb[problem.nq :])) and np.all(np.isinf(inst.ub[problem.nq :]))


def test_bounds_are_off_by_default_for_the_formulations_of_22():
    for formulation in ("paper", "projected", "condensed"):
        problem = qpbench.load_problem("sinusoid", formulation=formulation)
        assert not problem.accelerations_bounded
        inst = problem.instance(problem.q0, 0.0, np.full(problem.nq, 0.7))
        lo, hi = problem.box(problem.q0)
        np.testing.assert_array_equal(inst.lb[: problem.nq], lo)
        np.testing.assert_array_equal(inst.ub[: problem.nq], hi)
    on = replace(qpbench.load_problem("sinusoid", formulation="projected"), acceleration_bounds=True)
    inst = on.instance(on.q0, 0.0, np.zeros(on.nq))
    np.testing.assert_allclose(inst.ub[: on.nq], on.qdd_max * on.dt)


def test_soft_is_feasible_where_projected_is_not():
    projected, soft = fast_problem("projected"), fast_problem("soft")
    q, t = projected.q0, 0.0
    assert not qpbench.backend("daqp-native").step(projected.instance(q, t), projected.dt).ok
    inst = soft.instance(q, t)
    reference = qpsolvers.solve_problem(qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b, lb=inst.lb, ub=inst.ub),
                                        solver="proxqp", eps_abs=1e-10, eps_rel=0)
    assert reference.found
    for name in ("daqp-native", "osqp-native", "proxsuite-native", "clarabel-native", "qpsolvers:quadprog"):
        backend = qpbench.backend(name, preset="high")
        backend.reset(soft, q)
        step = backend.step(inst, soft.dt)
        assert step.ok, (name, step.reason)
        nq = soft.nq
        rcm_rows = inst.A[3:, :nq] @ step.qdot - inst.b[3:]
        assert np.abs(rcm_rows).max() < 1e-6, name  # the RCM rows stay hard
        assert np.all(step.qdot >= inst.lb[:nq] - 1e-7) and np.all(step.qdot <= inst.ub[:nq] + 1e-7), name
        np.testing.assert_allclose(step.qdot, reference.x[:nq], atol=1e-4, err_msg=name)


@pytest.mark.parametrize("w_tip", [1e7, 1e9])
def test_soft_converges_to_projected_where_projected_is_feasible(w_tip):
    projected = qpbench.load_problem("sinusoid", formulation="projected")
    soft = replace(projected.with_formulation("soft"), acceleration_bounds=False,
                   weights={**projected.weights, "w_tip": w_tip})
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, t = projected.q0 + 0.05 * rng.standard_normal(projected.nq), rng.uniform(0, 10)
        a, b = projected.instance(q, t), soft.instance(q, t)
        ref = qpsolvers.solve_problem(qpsolvers.Problem(a.P, a.q, A=a.A, b=a.b, lb=a.lb, ub=a.ub), solver="proxqp",
                                      eps_abs=1e-11, eps_rel=0)
        got = qpsolvers.solve_problem(qpsolvers.Problem(b.P, b.q, A=b.A, b=b.b, lb=b.lb, ub=b.ub), solver="proxqp",
                                      eps_abs=1e-11, eps_rel=0)
        nq = projected.nq
        assert np.all(ref.x[:nq] > a.lb[:nq] + 1e-3) and np.all(ref.x[:nq] < a.ub[:nq] - 1e-3)  # no bound active
        assert np.abs(got.x[:nq] - ref.x[:nq]).max() <= SOFT_GAP_PER_INVERSE_WEIGHT / w_tip


def test_closed_loop_commands_respect_the_acceleration_bounds():
    """The harness passes the applied command as qdot_prev: every change of command is within qdd_max dt."""
    problem = fast_problem("soft")
    result = qpbench.run(problem, "daqp-native", plant="kinematic", duration=0.5)
    step = np.abs(np.diff(np.vstack([np.zeros(problem.nq), result.series["qdot_cmd"]]), axis=0))
    assert np.all(step <= problem.qdd_max * problem.dt * (1 + 1e-9) + 1e-12)
    assert result.summary["accel_max"] <= problem.qdd_max.max() * (1 + 1e-9)
    assert result.summary["held_ticks"] == 0 and result.summary["safe"]


def test_forward_euler_refuses_soft_s_stiff_network_instead_of_running_for_hours():
    """W holds w_tip = 1e7: the RNN's stable Euler step would need ~1e7 substeps per period; the step fails at once."""
    problem = fast_problem("soft")
    backend = qpbench.backend("rnn")
    backend.reset(problem, problem.q0)
    step = backend.step(problem.instance(problem.q0, 0.0), problem.dt)
    assert not step.ok and "forward Euler would need" in step.reason and "Radau" in step.reason
