"""The strict hierarchy in one DAQP call (qpbench.backends.hierarchy; issue 21).

Backends daqp-hqp, daqp-hqp-compiled.

- the rows of a level turned to equal norms keep its least squares (any x) and have equal norms;
- the ``hierarchy`` formulation, solved as a QP, is ``condensed``'s optimum;
- DAQP normalizes rows: without the turn, its hierarchy is not the cascade's where a level
  cannot be met (fast: 1e-2 rad/s); with it, it is, up to DAQP's tolerances, along closed
  loops of the stress scenarios and of random starts (the reference: ``lex:daqp-native`` at
  preset high); where the two differ by more, both have the same task residuals and the
  cascade's objective is the lower (DAQP froze a bound of a degenerate level);
- the compiled tick gives Python's commands and statuses; the exported controller too;
- bad input: singular or non-finite states fail the tick with a reason.
"""

from __future__ import annotations

import shutil
import subprocess

import casadi as ca
import daqp
import numpy as np
import pytest

import qpbench
from qpbench.backends import c_controller
from qpbench.backends import compiled_tick as ct
from qpbench.backends import export
from qpbench.backends import c_sources
from qpbench.backends import hierarchy
from qpbench.sim.harness import simulate
from qpbench.sim.plants import make_plant
from qpbench.model.rows import equal_norm_rows

STRESS = ("fast", "unreachable", "start_moving", "near_limit", "singular", "noise")


def turned(k: int) -> ca.Function:
    T, v = ca.SX.sym("T", k, 7), ca.SX.sym("v", k)
    return ca.Function("turned", [T, v], list(equal_norm_rows(T, v)))


@pytest.mark.parametrize("k", [2, 3])
def test_equal_norm_rows_keep_the_least_squares(k):
    rng, f = np.random.default_rng(k), turned(k)
    for trial in range(300):
        T = rng.normal(size=(k, 7)) * rng.uniform(0.01, 10.0, size=(k, 1))
        if trial % 5 == 0:
            T[1] = 2.0 * T[0]  # dependent rows
        if trial % 7 == 0:
            T = np.eye(k, 7)  # already equal and orthogonal: no rotation to find
        v = rng.normal(size=k)
        U, u = (np.array(a) for a in f(T, v))
        norms = np.sum(U**2, axis=1)
        assert np.ptp(norms) <= 1e-12 * norms.mean()
        np.testing.assert_allclose(
            U.T @ U, T.T @ T, atol=1e-12 * (1 + np.abs(T).max() ** 2)
        )  # U orthogonal
        x = rng.normal(size=7)
        assert abs(np.linalg.norm(U @ x - u.ravel()) - np.linalg.norm(T @ x - v)) <= 1e-12 * (
            1 + np.abs(v).max()
        )


def test_equal_norm_rows_refuses_four_rows():
    with pytest.raises(ValueError, match="4 rows"):
        equal_norm_rows(ca.SX.sym("T", 4, 7), ca.SX.sym("v", 4))


def test_the_hierarchy_formulation_as_a_qp_is_condensed(problems_by_formulation):
    import qpsolvers

    h, c = problems_by_formulation["hierarchy"], problems_by_formulation["condensed"]
    for t in (0.0, 1.3, 4.0):
        a, b = h.instance(h.q0, t), c.instance(c.q0, t)
        assert a.certified() and a.A.shape == (5, 7)
        xa = qpsolvers.solve_qp(a.P, a.q, A=a.A, b=a.b, lb=a.lb, ub=a.ub, solver="quadprog")
        xb = qpsolvers.solve_qp(b.P, b.q, A=b.A, b=b.b, lb=b.lb, ub=b.ub, solver="quadprog")
        np.testing.assert_allclose(xa, xb, atol=1e-10)


def cascade_states(name: str, ticks: int, seed: int = 0) -> tuple[qpbench.Problem, list]:
    """The instances of a closed loop of the reference cascade, with its commands."""
    problem = qpbench.load_problem(name, seed=seed)
    reference = qpbench.backend("lex:daqp-native", preset="high")
    states, solve = [], reference.solve

    def spy(inst, dt):
        step = solve(inst, dt)
        states.append((inst, step))
        return step

    reference.solve = spy
    simulate(problem, reference, make_plant("dynamic", problem), ticks)
    return problem, states


@pytest.fixture(scope="module")
def closed_loops():
    loops = {name: cascade_states(name, 1200) for name in STRESS}
    loops.update(
        {f"random_start:{seed}": cascade_states("random_start", 600, seed) for seed in (1, 2)}
    )
    return loops


def test_without_equal_norms_daqp_weighs_each_row(closed_loops):
    """The failing variant: DAQP's row normalization changes an infeasible level's least squares."""
    from qpbench.backends.lexicographic import tasks

    problem, states = closed_loops["fast"]
    backend = qpbench.backend("daqp-hqp")
    backend.reset(problem, problem.q0)
    worst = 0.0
    for inst, reference in states[::10]:
        H, f, _, _, lo, hi = backend.levels(inst)
        t = tasks(inst, (lo, hi))
        as_written = hierarchy.daqp_data(
            H, f, np.vstack([t.J, t.Jr]), np.concatenate([t.v_d, t.vr]), lo, hi
        )
        x, _, _, _ = daqp.solve(
            *as_written[:5],
            np.zeros(12, dtype=np.intc),
            as_written.break_points,
            **hierarchy.DAQP_TUNED,
        )
        worst = max(worst, float(np.abs(x - reference.qdot).max()))
    assert worst > 1e-3


@pytest.mark.parametrize("loop", [*STRESS, "random_start:1", "random_start:2"])
def test_daqp_hqp_is_the_cascade(closed_loops, loop):
    problem, states = closed_loops[loop]
    backend = qpbench.backend("daqp-hqp")
    backend.reset(problem, problem.q0)
    diffs = []
    for inst, reference in states:
        step = backend.step(inst, problem.dt)
        assert step.ok and reference.ok
        H, f, A, b, lo, hi = backend.levels(inst)
        diff = float(np.abs(step.qdot - reference.qdot).max())
        diffs.append(diff)
        tip, rcm = hierarchy.task_residuals(A, b, step.qdot)
        tip_ref, rcm_ref = hierarchy.task_residuals(A, b, reference.qdot)
        assert (
            rcm <= rcm_ref + 1e-6 and tip <= tip_ref + 1e-6
        )  # every level as good as the cascade's
        assert hierarchy.box_residual(step.qdot, lo, hi) <= backend.accuracy
        if (
            diff > 1e-5
        ):  # a degenerate level: same residuals, the cascade's objective is the optimum
            ours, optimum = (0.5 * x @ H @ x + f @ x for x in (step.qdot, reference.qdot))
            assert abs(tip - tip_ref) <= 1e-6 and ours >= optimum - 1e-9
    diffs = np.array(diffs)
    assert np.median(diffs) <= 3e-6 and np.percentile(diffs, 99) <= 1e-5, (
        np.median(diffs),
        diffs.max(),
    )


def test_the_compiled_tick_gives_pythons_commands(problems_by_formulation):
    problem = qpbench.load_problem("fast")
    compiled = qpbench.run(problem, "daqp-hqp-compiled", duration=1.5)
    assert qpbench.backend("daqp-hqp-compiled").fused
    python = qpbench.run(problem.with_formulation("hierarchy"), "daqp-hqp", duration=1.5)
    np.testing.assert_allclose(
        compiled.series["qdot_cmd"], python.series["qdot_cmd"], rtol=0, atol=1e-9
    )
    np.testing.assert_array_equal(compiled.series["status"], python.series["status"])
    assert compiled.summary["held_ticks"] == 0 and compiled.summary["rcm_max_mm"] < 0.5


def test_compiled_solve_of_any_instance_and_statuses_agree(sinusoid):
    compiled, python = qpbench.backend("daqp-hqp-compiled"), qpbench.backend("daqp-hqp")
    hierarchy_problem = ct.hierarchy_problem(sinusoid)
    for backend in (compiled, python):
        backend.reset(sinusoid, sinusoid.q0)
    assert compiled.compiled
    rng = np.random.default_rng(3)
    for k in range(40):
        q = sinusoid.q0 + rng.normal(scale=0.05, size=7)
        prev = rng.normal(scale=0.05, size=7)
        inst = sinusoid.instance(q, 0.1 * k, prev)
        a, b = (
            compiled.step(inst, 1e-3),
            python.step(hierarchy_problem.instance(q, 0.1 * k, prev), 1e-3),
        )
        assert a.status == b.status, (a.reason, b.reason)
        np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-12)
        assert a.info["tip_residual"] == pytest.approx(b.info["tip_residual"], abs=1e-12)


@pytest.mark.parametrize("name", ["daqp-hqp", "daqp-hqp-compiled"])
def test_a_singular_or_invalid_state_fails_the_tick_with_a_reason(sinusoid, name):
    from qpbench.sim.harness import _solve  # the closed loop's own path, fused or not

    backend = qpbench.backend(name)
    problem = sinusoid.with_formulation("hierarchy")
    backend.reset(problem, problem.q0)
    singular = np.zeros(7)  # the arm stretched upright: J_T J_T^T singular
    for q, words in (
        (singular, "SingularConfiguration"),
        (np.full(7, np.nan), "finite joint angles"),
    ):
        step, _ = _solve(problem, backend, q, 0.0, 1e-3, np.zeros(7))
        assert step.status is qpbench.Status.FAILED and words in step.reason, step.reason
        assert not step.qdot.any()


def test_options_are_checked_up_front():
    with pytest.raises(ValueError, match="unknown solver option"):
        qpbench.backend("daqp-hqp", options={"rho_sofft": 1e-8})
    with pytest.raises(ValueError, match="not in the hierarchy tick's DAQP"):
        qpbench.backend("daqp-hqp-compiled", options={"eq_reduction": 1})
    assert qpbench.backend("daqp-hqp", options={"rho_soft": 1e-7}).options["rho_soft"] == 1e-7
    assert qpbench.backend("daqp-hqp", preset="high").options["primal_tol"] == 1e-9


def test_the_daqp_it_links_matches_the_declared_api(sinusoid):
    tick = c_controller.load_tick(ct.hierarchy_problem(sinusoid), c_sources.HIERARCHY_TICK)
    assert tick is not None and tick.lib.qpbench_daqp_abi() == 0


@pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and a C compiler"
)
def test_the_exported_hierarchy_builds_and_agrees_with_python(tmp_path):
    problem = qpbench.load_problem("fast")
    run = qpbench.run(problem, "daqp-hqp-compiled", duration=0.5)
    export.export_controller(problem, tmp_path, solver="daqp-hqp")
    build = subprocess.run(["make", "-C", str(tmp_path)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    previous = np.vstack([np.zeros((1, 7)), run.series["qdot_cmd"][:-1]])
    np.savetxt(
        tmp_path / "states.txt",
        np.column_stack([run.series["t"], run.series["q"], previous]),
        fmt="%.17g",
    )
    out = subprocess.run(["./driver", "states.txt"], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    rows = np.loadtxt(out.stdout.splitlines())
    np.testing.assert_array_equal(rows[:, 0], run.series["status"])
    np.testing.assert_allclose(rows[:, 3:], run.series["qdot_cmd"], rtol=0, atol=1e-9)
