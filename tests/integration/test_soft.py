"""Formulation ``soft`` and the acceleration bounds (docs/problem.md, "soft").

``soft`` must be feasible where ``projected`` is not (a tip out of reach
within the box) and where its RCM rows with the target of (20) are not (a
start off the trocar at rest inside the acceleration bounds), keep the RCM
rows exact, give an RCM residual within a stated bound of the least the box
allows (against scipy's bounded least squares and the lexicographic
cascade), and converge to ``projected`` as its tip weight grows where
``projected`` is feasible and no bound is active.  The RCM target's limit
(:func:`qpbench.model.bounds.reachable_rcm_target`) is checked against a convex hull.
The acceleration bounds must be the formula of
:func:`qpbench.model.bounds.acceleration_box` in the compiled graph, and the closed
loop must feed them the previous command.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import qpsolvers
from scipy.optimize import lsq_linear
from scipy.spatial import ConvexHull

import qpbench
from qpbench.model.bounds import RCM_REACH_MARGIN, acceleration_box, reachable_rcm_target

#: |qdot_soft - qdot_projected| per unit of 1 / w_tip (rad/s), the bound the docs state: the slack
#: trades
#: the tip rows against the other terms of (21), whose gradient is of order h1 |qdot| + h2 |J^T
#: v_d|.
SOFT_GAP_PER_INVERSE_WEIGHT = 5e4


def fast_problem(formulation: str, **changes):
    """The nominal sinusoid made 2.5 times larger and 15 times faster.

    The tip outruns the velocity box.
    """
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
    on = replace(
        qpbench.load_problem("sinusoid", formulation="projected"), acceleration_bounds=True
    )
    inst = on.instance(on.q0, 0.0, np.zeros(on.nq))
    np.testing.assert_allclose(inst.ub[: on.nq], on.qdd_max * on.dt)


def test_soft_is_feasible_where_projected_is_not():
    projected, soft = fast_problem("projected"), fast_problem("soft")
    q, t = projected.q0, 0.0
    assert not qpbench.backend("daqp-native").step(projected.instance(q, t), projected.dt).ok
    inst = soft.instance(q, t)
    reference = qpsolvers.solve_problem(
        qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b, lb=inst.lb, ub=inst.ub),
        solver="proxqp",
        eps_abs=1e-10,
        eps_rel=0,
    )
    assert reference.found
    for name in (
        "daqp-native",
        "osqp-native",
        "proxsuite-native",
        "clarabel-native",
        "qpsolvers:quadprog",
    ):
        backend = qpbench.backend(name, preset="high")
        backend.reset(soft, q)
        step = backend.step(inst, soft.dt)
        assert step.ok, (name, step.reason)
        nq = soft.nq
        rcm_rows = inst.A[3:, :nq] @ step.qdot - inst.b[3:]
        assert np.abs(rcm_rows).max() < 1e-6, name  # the RCM rows stay hard
        assert np.all(step.qdot >= inst.lb[:nq] - 1e-7) and np.all(
            step.qdot <= inst.ub[:nq] + 1e-7
        ), name
        np.testing.assert_allclose(step.qdot, reference.x[:nq], atol=1e-4, err_msg=name)


@pytest.mark.parametrize("w_tip", [1e7, 1e9])
def test_soft_converges_to_projected_where_projected_is_feasible(w_tip):
    projected = qpbench.load_problem("sinusoid", formulation="projected")
    soft = replace(
        projected.with_formulation("soft"),
        acceleration_bounds=False,
        weights={**projected.weights, "w_tip": w_tip},
    )
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, t = projected.q0 + 0.05 * rng.standard_normal(projected.nq), rng.uniform(0, 10)
        a, b = projected.instance(q, t), soft.instance(q, t)
        ref = qpsolvers.solve_problem(
            qpsolvers.Problem(a.P, a.q, A=a.A, b=a.b, lb=a.lb, ub=a.ub),
            solver="proxqp",
            eps_abs=1e-11,
            eps_rel=0,
        )
        got = qpsolvers.solve_problem(
            qpsolvers.Problem(b.P, b.q, A=b.A, b=b.b, lb=b.lb, ub=b.ub),
            solver="proxqp",
            eps_abs=1e-11,
            eps_rel=0,
        )
        nq = projected.nq
        assert np.all(ref.x[:nq] > a.lb[:nq] + 1e-3) and np.all(
            ref.x[:nq] < a.ub[:nq] - 1e-3
        )  # no bound active
        assert np.abs(got.x[:nq] - ref.x[:nq]).max() <= SOFT_GAP_PER_INVERSE_WEIGHT / w_tip


def test_closed_loop_commands_respect_the_acceleration_bounds():
    """The harness passes the applied command as qdot_prev.

    Every change of command is within qdd_max dt.
    """
    problem = fast_problem("soft")
    result = qpbench.run(problem, "daqp-native", plant="kinematic", duration=0.5)
    step = np.abs(np.diff(np.vstack([np.zeros(problem.nq), result.series["qdot_cmd"]]), axis=0))
    assert np.all(step <= problem.qdd_max * problem.dt * (1 + 1e-9) + 1e-12)
    assert result.summary["accel_max"] <= problem.qdd_max.max() * (1 + 1e-9)
    assert result.summary["held_ticks"] == 0 and result.summary["safe"]


def test_forward_euler_refuses_soft_s_stiff_network_instead_of_running_for_hours():
    """W holds w_tip = 1e7.

    The RNN's stable Euler step would need ~1e7 substeps per period; the step fails at once.
    """
    problem = fast_problem("soft")
    backend = qpbench.backend("rnn")
    backend.reset(problem, problem.q0)
    step = backend.step(problem.instance(problem.q0, 0.0), problem.dt)
    assert not step.ok and "forward Euler would need" in step.reason and "Radau" in step.reason


# ---------------------------------------------- off the trocar: the RCM target the box reaches
def off_trocar(seed: int) -> qpbench.Problem:
    """A start of ``random_start``: the shaft 5 mm off the trocar, the tip up to 50 mm off."""
    return qpbench.load_problem("random_start", formulation="soft", seed=seed)


def zonotope(Jr: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Centre c, inradius rho and circumradius R (about c) of the rates ``Jr [lo, hi]``.

    From their convex hull, independently of :func:`reachable_rcm_target`'s support function:
    the 2^k vertices ``c +- g_1 ... +- g_k`` of the nonzero generators, scipy's hull, the least
    distance from c to its edges.
    """
    half, c = (hi - lo) / 2, Jr @ ((lo + hi) / 2)
    G = (Jr * half)[:, np.linalg.norm(Jr * half, axis=0) > 0]
    signs = itertools.product((-1.0, 1.0), repeat=G.shape[1])
    vertices = np.array([c + G @ np.array(sign) for sign in signs])
    R = float(np.max(np.linalg.norm(vertices - c, axis=1)))
    if np.linalg.matrix_rank(vertices - c, tol=1e-14) < 2:  # a point or a segment: no disk inside
        return c, 0.0, R
    hull = ConvexHull(vertices)
    return c, float(np.min(-(hull.equations[:, :2] @ c + hull.equations[:, 2]))), R


def target(Jr: np.ndarray, vr: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """:func:`reachable_rcm_target` evaluated on CasADi DM arguments: the graph's own code."""
    return np.asarray(reachable_rcm_target(ca.DM(Jr), ca.DM(vr), ca.DM(lo), ca.DM(hi))).ravel()


def least_residual(Jr: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """min |Jr qdot - v| over the box: scipy's bounded least squares, no QP solver involved.

    scipy wants lo < hi: the pinned joints (lo = hi) are moved to the right-hand side.
    """
    free = hi > lo
    rest = v - Jr[:, ~free] @ lo[~free]
    if not free.any():
        return float(np.linalg.norm(rest))
    fit = lsq_linear(Jr[:, free], rest, bounds=(lo[free], hi[free]), method="bvls", tol=1e-15)
    return float(np.linalg.norm(fit.fun))


def random_boxes(rng: np.random.Generator, count: int):
    """``(Jr, lo, hi)``: random widths, some joints pinned (lo = hi), joint 7's column zero."""
    for k in range(count):
        Jr = rng.normal(size=(2, 7)) * 0.4
        Jr[:, 6] = 0.0
        centre, width = rng.uniform(-0.5, 0.5, 7), rng.uniform(0.0, 0.022, 7)
        width[rng.random(7) < 0.2 * (k % 3)] = 0.0
        yield Jr, centre - width / 2, centre + width / 2


def test_the_rcm_target_is_the_point_of_the_inscribed_disk_nearest_v_rcm():
    """Inside margin rho: v bit for bit; outside: c + margin rho (v - c) / |v - c|; reachable."""
    rng = np.random.default_rng(7)
    outside = 0
    for Jr, lo, hi in random_boxes(rng, 60):
        c, rho, _ = zonotope(Jr, lo, hi)
        reach = RCM_REACH_MARGIN * rho
        for scale in (0.3, 1.0, 3.0):
            v = c + scale * rho * rng.normal(size=2) + (scale > 1) * 0.01 * rng.normal(size=2)
            got, d = target(Jr, v, lo, hi), v - c
            if np.linalg.norm(d) <= reach * (1 - 1e-9):
                np.testing.assert_array_equal(got, v)
            elif np.linalg.norm(d) > reach * (1 + 1e-9):
                outside += 1
                expected = c + reach * d / np.linalg.norm(d)
                np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
            assert least_residual(Jr, got, lo, hi) < 1e-12  # some qdot of the box reaches it
    assert outside > 60


def test_degenerate_boxes_give_the_centre_s_rate():
    """No disk fits in a point or a segment (all joints pinned, parallel generators): c."""
    Jr = np.array([[0.3, -0.2, 0.5, 0.1, 0.0, 0.2, 0.0], [0.1, 0.4, -0.3, 0.2, 0.6, -0.1, 0.0]])
    lo = np.linspace(-0.1, 0.1, 7)
    v = np.array([0.02, -0.01])
    np.testing.assert_allclose(target(Jr, v, lo, lo), Jr @ lo, rtol=0, atol=1e-15)
    hi = lo.copy()
    hi[[0, 2]] += 0.01
    Jr[:, 2] = 2.0 * Jr[:, 0]  # the two free joints move the RCM rate along one line
    np.testing.assert_allclose(target(Jr, v, lo, hi), Jr @ ((lo + hi) / 2), rtol=0, atol=1e-15)


def test_soft_is_feasible_off_the_trocar_at_rest_where_the_rcm_rows_of_20_are_not():
    """At rest the box allows qdd_max dt = 0.011 rad/s per joint, less than -k2 E_rcm asks.

    With the target of (20) in the hard RCM rows (``soft`` before the limit) no command of
    the box meets them -- scipy's bounded least squares leaves a residual, ProxQP and
    Clarabel report the QP infeasible -- and a held tick keeps the robot at rest, so the
    next tick is the same QP.  With the limited target every solver solves it, and the RCM
    rows hold exactly.
    """
    for seed in range(4):
        problem = off_trocar(seed)
        nq = problem.nq
        inst = problem.instance(problem.q0, 0.0, np.zeros(nq))
        lo, hi, Jr = inst.lb[:nq], inst.ub[:nq], inst.A[3:, :nq]
        v_rcm = inst.N.T @ inst.v_rcm
        assert np.isclose(np.linalg.norm(inst.rcm_error), 0.005)
        assert np.all(hi <= 0.0111) and np.all(lo >= -0.0111)
        assert least_residual(Jr, v_rcm, lo, hi) > 0.2 * np.linalg.norm(v_rcm)
        b_20 = np.concatenate([inst.b[:3], v_rcm])
        former = qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=b_20, lb=inst.lb, ub=inst.ub)
        assert not qpsolvers.solve_problem(former, solver="proxqp").found
        assert not qpsolvers.solve_problem(former, solver="clarabel").found
        new = qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b, lb=inst.lb, ub=inst.ub)
        reference = qpsolvers.solve_problem(new, solver="proxqp", eps_abs=1e-10, eps_rel=0)
        assert reference.found
        for name in (
            "daqp-native",
            "osqp-native",
            "proxsuite-native",
            "clarabel-native",
            "qpsolvers:quadprog",
        ):
            backend = qpbench.backend(name, preset="high")
            backend.reset(problem, problem.q0)
            step = backend.step(inst, problem.dt)
            assert step.ok, (seed, name, step.reason)
            assert np.abs(Jr @ step.qdot - inst.b[3:]).max() < 1e-6, name  # the RCM rows: hard
            # OSQP, first order, is within 1e-5 here at its high preset (and says inaccurate)
            atol = 1e-9 if step.status is qpbench.Status.SOLVED else 1e-4
            np.testing.assert_allclose(
                step.qdot, reference.x[:nq], atol=atol, err_msg=f"{name}, seed {seed}"
            )


def rest_and_moving_states(seed: int):
    """``(problem, instance, at_rest)`` at the start of ``random_start`` seed ``seed``.

    At rest, then with a previous command of up to 0.05 rad/s per joint (which may carry
    the shaft off faster than one tick can stop).
    """
    problem = off_trocar(seed)
    yield problem, problem.instance(problem.q0, 0.0, np.zeros(problem.nq)), True
    prev = np.random.default_rng(seed).uniform(-0.05, 0.05, problem.nq)
    yield problem, problem.instance(problem.q0, 0.2, prev), False


@pytest.mark.parametrize("seed", range(4))
def test_rcm_residual_is_within_the_stated_bound_of_the_least_the_box_allows(seed):
    """r* <= |Jr qdot - v_rcm| <= r* + R - margin rho, r* the least (scipy; the cascade's level 1).

    The residual is max(0, |v_rcm - c| - margin rho) (the disk), and Z lies in the disk of
    radius R about c, so it is at most R - margin rho above r*.  At rest it is below
    |v_rcm|: the RCM error decreases from the first tick.
    """
    for problem, inst, at_rest in rest_and_moving_states(seed):
        nq = problem.nq
        lo, hi, Jr, v_rcm = inst.lb[:nq], inst.ub[:nq], inst.A[3:, :nq], inst.N.T @ inst.v_rcm
        least = least_residual(Jr, v_rcm, lo, hi)
        lex = qpbench.backend("lex:daqp-native")
        lex.reset(problem, problem.q0)
        assert abs(np.linalg.norm(Jr @ lex.step(inst, problem.dt).qdot - v_rcm) - least) < 1e-8
        backend = qpbench.backend("daqp-native")
        backend.reset(problem, problem.q0)
        step = backend.step(inst, problem.dt)
        assert step.ok, step.reason
        residual = np.linalg.norm(Jr @ step.qdot - v_rcm)
        c, rho, R = zonotope(Jr, lo, hi)
        reach = RCM_REACH_MARGIN * rho
        assert residual == pytest.approx(max(0.0, np.linalg.norm(v_rcm - c) - reach), abs=1e-9)
        assert least - 1e-9 <= residual <= least + R - reach + 1e-9
        if at_rest:  # d/dt |e|^2 / 2 = e . (Jr qdot) = e . (v_rcm + r) < 0 if |r| < k2 |e|
            assert residual < 0.8 * np.linalg.norm(v_rcm)


def test_where_the_target_is_reachable_the_rcm_rows_are_those_of_condensed_bit_for_bit(sinusoid):
    """Along the nominal task the limit never acts: the RCM rows are ``condensed``'s."""
    soft, condensed = sinusoid.with_formulation("soft"), sinusoid.with_formulation("condensed")
    run = qpbench.run(soft, "daqp-native", plant="dynamic", duration=1.0)
    previous = np.vstack([np.zeros(sinusoid.nq), run.series["qdot_cmd"][:-1]])
    for q, t, prev in list(zip(run.series["q"], run.series["t"], previous))[::10]:
        a, b = soft.instance(q, t, prev), condensed.instance(q, t, prev)
        np.testing.assert_array_equal(a.b, b.b)
        np.testing.assert_array_equal(a.A[:, : sinusoid.nq], b.A)


def test_short_closed_loop_off_the_trocar_is_never_held_and_closes_the_gap():
    """0.5 s from 5 mm off the trocar: no tick held or failed, |E_rcm| shrinking every tick."""
    problem = off_trocar(3)
    result = qpbench.run(problem, "daqp-native", plant="kinematic", duration=0.5)
    assert result.summary["held_ticks"] == 0 and result.summary["failures"] == 0
    rcm = result.series["rcm_error_mm"]
    assert np.isclose(rcm[0], 5.0) and np.all(np.diff(rcm) <= 1e-9)
    assert rcm[-1] < 0.2 * rcm[0]  # e^(-k2 t) = 0.08 at 0.5 s, less the first ticks' ramp


@pytest.mark.parametrize("name", ["nullspace", "vprnn", "vprnn-paper"])
def test_the_baselines_that_clip_refuse_softs_acceleration_box(problems_by_formulation, name):
    """Clipped to soft's acceleration box, nullspace lost the trocar by 1.16 m on the sinusoid.

    They refuse it in one line; without the acceleration bounds they keep the trocar.
    """
    soft = problems_by_formulation["soft"]
    match = f"backend '{name}' does not solve formulation 'soft' with the acceleration bounds"
    with pytest.raises(ValueError, match=match) as e:
        qpbench.run(soft, name, plant="kinematic", duration=0.01)
    assert "\n" not in str(e.value)
    free = replace(soft, acceleration_bounds=False)
    assert not qpbench.registry().factory(name).refusal("soft", False)
    result = qpbench.run(free, name, plant="kinematic", duration=0.1)
    assert result.summary["rcm_max_mm"] < 0.01
