"""The neural-dynamics backends: VPRNN (26)-(29) of Hu et al. and the RNN of Jin et al. 2017.

Reference answers come from an independent solver (ProxQP through qpsolvers,
eps_abs = 1e-12) or from scipy's ODE integrators; nothing is hard-coded.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
import qpsolvers
from scipy.integrate import quad, solve_ivp

import qpbench
from qpbench.backends import network
from qpbench.backends.base import Status
from qpbench.model.codegen import CompiledFunction, SXFunction
from qpbench.solvers.rnn import CHUNK, RNN, RNN_WEIGHTS, CompiledEuler

DT = 1e-3


def reference(inst):
    """High-accuracy solution of the instance's QP (22), box included."""
    problem = qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b, lb=inst.lb, ub=inst.ub)
    solution = qpsolvers.solve_problem(problem, solver="proxqp", eps_abs=1e-12, eps_rel=0)
    assert solution.found and solution.primal_residual() < 1e-10
    return solution.x[:7]


def run(backend, instances, dt=DT):
    """Step ``backend`` through ``instances``; the list of StepResults."""
    return [backend.step(inst, dt) for inst in instances]


def make(name, problem, **settings):
    b = qpbench.backend(name, **settings)
    b.reset(problem, problem.q0)
    return b


def path(problem, ticks, start=0.3, dt=DT):
    """Instances along a smooth joint path q(t) = q0 + (t - start) v.

    v is the reference qdot at q0.
    """
    v = reference(problem.instance(problem.q0, start))
    return [problem.instance(problem.q0 + k * dt * v, start + k * dt) for k in range(ticks)]


def box_active(problem):
    """The instance at (q0, 0.3 s) with joint 1's lower bound at half its unconstrained qdot.

    Feasible, and the bound is active.
    """
    inst = problem.instance(problem.q0, 0.3)
    x_eq = np.linalg.lstsq(inst.W, inst.l, rcond=1e-10)[0][:7]
    assert x_eq[0] < -0.01  # the bound cuts the equality-constrained solution
    lb = inst.lb.copy()
    lb[0] = 0.5 * x_eq[0]
    return replace(inst, lb=lb), x_eq


@pytest.fixture(scope="module")
def off_trocar(problems_by_formulation):
    """An instance a few millimetres off the trocar, per well-posed formulation."""
    q = problems_by_formulation["projected"].q0 + np.random.default_rng(5).uniform(-0.01, 0.01, 7)
    out = {f: problems_by_formulation[f].instance(q, 0.3) for f in ("projected", "condensed")}
    assert 1.0 < out["projected"].diagnostics()["rcm_error_mm"] < 10.0
    return out


def test_neural_backends_are_available():
    names = qpbench.registry().names()
    assert "vprnn" in names and "rnn" in names
    assert not qpbench.backend("vprnn").is_qp and not qpbench.backend("rnn").is_qp


@pytest.mark.parametrize(
    "settings, word",
    [
        ({"gain": "linear"}, "gain"),
        ({"cap": 0.5}, "cap"),
        ({"beta": -1.0}, "beta"),
        ({"integrator": "rk4"}, "integrator"),
        ({"projection": "clip"}, "projection"),
        ({"substeps": 0}, "substeps"),
        ({"delta_minus": 1.0}, "delta_minus"),
        ({"linear_solve": "qr"}, "linear_solve"),
        ({"init": "ones"}, "init"),
        ({"tau": 1.0}, "unknown settings"),
    ],
)
def test_bad_settings_name_the_setting(settings, word):
    with pytest.raises(ValueError, match=word):
        qpbench.backend("vprnn", **settings)


def test_rnn_rejects_unknown_weights():
    with pytest.raises(ValueError, match="weights"):
        qpbench.backend("rnn", weights="paper")


@pytest.mark.parametrize("kind", network.GAINS)
def test_gain_schedule_and_its_integral(kind):
    gain = network.Gain(kind, beta=7.0, cap=3.0, power=0.5)
    expected = {
        "exp": lambda t: 7.0 * math.exp(t),
        "capped": lambda t: 7.0 * min(math.exp(t), 3.0),
        "power": lambda t: 7.0 * (t**0.5 + 0.5),
        "constant": lambda t: 7.0,
    }[kind]
    for t in (0.0, 0.3, 1.0, 2.5):
        assert gain(t) == pytest.approx(expected(t), rel=1e-14)
    for t0, t1 in ((0.0, 0.4), (0.5, 1.7), (1.2, 3.0)):
        assert gain.integral(t0, t1) == pytest.approx(
            quad(expected, t0, t1, points=[math.log(3.0)])[0], rel=1e-10
        )


@pytest.mark.parametrize("delta0", [0.3, -0.7, 5.0, -12.0, 40.0])
@pytest.mark.parametrize("kind", ["exp", "power"])
def test_saturation_flow_solves_27_28(delta0, kind):
    """The closed-form flow of d(delta)/dt = -gamma(t) phi(delta) against scipy's integrator."""
    gain, lo, hi = network.Gain(kind, beta=3.0, power=2.0), -2.0, 4.0
    ode = solve_ivp(
        lambda t, d: -gain(t) * np.clip(d, lo, hi), (0.2, 1.1), [delta0], rtol=1e-11, atol=1e-13
    )
    exact = network.saturation_flow(np.array([delta0]), gain.integral(0.2, 1.1), lo, hi)
    assert exact[0] == pytest.approx(ode.y[0, -1], rel=1e-7, abs=1e-11)


def check_matches(step, ref, backend):
    assert step.status is Status.SOLVED, step.reason
    assert step.info["kkt_residual"] < backend.accuracy
    assert np.abs(step.qdot - ref).max() < backend.tolerance
    assert step.primal_residual < backend.tolerance


@pytest.mark.parametrize("integrator", ["exact", "euler", "RK45"])
@pytest.mark.parametrize("formulation", qpbench.FORMULATIONS_OF_22)
def test_vprnn_matches_reference_on_a_frozen_instance(
    problems_by_formulation, formulation, integrator
):
    problem = problems_by_formulation[formulation]
    inst = problem.instance(problem.q0, 0.3)  # on the trocar
    b = make("vprnn", problem, integrator=integrator)
    check_matches(run(b, [inst] * 40)[-1], reference(inst), b)


@pytest.mark.parametrize("formulation", ["projected", "condensed"])
def test_vprnn_matches_reference_off_the_trocar(off_trocar, problems_by_formulation, formulation):
    inst = off_trocar[formulation]
    b = make("vprnn", problems_by_formulation[formulation])
    check_matches(run(b, [inst] * 40)[-1], reference(inst), b)


def test_vprnn_paper_off_the_trocar_is_never_solved(problems_by_formulation, off_trocar):
    """The paper's equalities are inconsistent there.

    Least squares leaves a residual, flagged inaccurate.
    """
    paper = problems_by_formulation["paper"]
    inst = paper.instance(off_trocar["projected"].q_state, 0.3)
    steps = run(make("vprnn", paper), [inst] * 40)
    assert all(s.status is Status.INACCURATE and "not converged" in s.reason for s in steps)
    assert steps[-1].info["kkt_residual"] == pytest.approx(
        inst.diagnostics()["eq_residual"], rel=0.5
    )


@pytest.mark.parametrize(
    "settings", [{"integrator": "exact"}, {"integrator": "RK45", "rtol": 1e-9, "atol": 1e-12}]
)
def test_vprnn_tracks_a_moving_instance(problems_by_formulation, settings):
    """Once converged, qdot follows the reference tick by tick.

    RK45's residual floor is set by its rtol.
    """
    problem = problems_by_formulation["projected"]
    instances = path(problem, 60)
    b = make("vprnn", problem, **settings)
    steps = run(b, instances)
    for inst, step in list(zip(instances, steps))[30::5]:
        check_matches(step, reference(inst), b)


def test_ode_of_29_reproduces_the_exact_flow(problems_by_formulation):
    """(29) integrated by RK45 lands where the closed-form flow of (27) does.

    With the finite-difference Wdot, ldot.

    Were the -Wdot z + ldot terms wrong, the residual would lag the moving
    instance by about |Wdot z - ldot| / gamma and the states would differ.
    """
    problem = problems_by_formulation["projected"]
    instances = path(problem, 25)
    common = dict(init="random", seed=4, delta_minus=-np.inf, delta_plus=np.inf)
    exact = run(make("vprnn", problem, integrator="exact", **common), instances)
    ode = run(
        make("vprnn", problem, integrator="RK45", rtol=1e-11, atol=1e-12, **common), instances
    )
    for a, b in zip(exact, ode):
        assert np.abs(a.x - b.x).max() < 1e-7
        assert a.info["kkt_residual"] == pytest.approx(b.info["kkt_residual"], rel=1e-4, abs=1e-10)


def test_finite_difference_derivatives_match_central_differences(problems_by_formulation):
    """Wdot = (W_k - W_{k-1}) / dt against a central difference of problem.instance.

    Along the motion.
    """
    problem = problems_by_formulation["projected"]
    q, t, dt, eps = problem.q0, 0.3, 1e-5, 1e-6
    qdot = reference(problem.instance(q, t))
    b = make("vprnn", problem, integrator="euler")
    run(b, [problem.instance(q - dt * qdot, t - dt), problem.instance(q, t)], dt)
    ahead, behind = (
        problem.instance(q + eps * qdot, t + eps),
        problem.instance(q - eps * qdot, t - eps),
    )
    W_dot, l_dot = (ahead.W - behind.W) / (2 * eps), (ahead.l - behind.l) / (2 * eps)
    assert np.abs(W_dot).max() > 1e-2 and np.abs(l_dot).max() > 1e-2  # the instance does move
    assert np.abs(b.W_dot - W_dot).max() < 1e-3 * np.abs(W_dot).max()
    assert np.abs(b.l_dot - l_dot).max() < 1e-3 * np.abs(l_dot).max()


def convergence_time(problem, inst, ticks, dt, **settings):
    """Neural time after which |W z - l| stays below 1e-9.

    From a seeded random z0 on a frozen instance.
    """
    b = make("vprnn", problem, init="random", seed=3, preset="high", **settings)
    residuals = [s.info["kkt_residual"] for s in run(b, [inst] * ticks, dt)]
    assert residuals[0] > 1.0 and residuals[-1] < 1e-9
    assert b.converged_at is not None
    first_below_for_good = dt * (max(k for k, r in enumerate(residuals) if r > 1e-9) + 2)
    assert b.converged_at == pytest.approx(first_below_for_good)
    return b.converged_at


def test_vprnn_converges_from_random_z0_faster_than_fixed_gain(problems_by_formulation):
    """The paper's claim, measured: beta exp(t) reaches 1e-9 sooner than the constant gain beta.

    At Table I's beta = 1e3 the network converges within ~30 ms, where exp(t)
    is still ~1: the gain is measurable only at a 0.1 ms period.  With a
    smaller beta convergence takes seconds and exp(t) halves the time.
    """
    problem = problems_by_formulation["projected"]
    inst = problem.instance(problem.q0, 0.3)
    t_exp = convergence_time(problem, inst, 400, 1e-4, gain="exp")
    t_fixed = convergence_time(problem, inst, 400, 1e-4, gain="constant")
    assert t_exp < t_fixed
    t_exp = convergence_time(problem, inst, 3500, 1e-3, gain="exp", beta=10.0)
    t_fixed = convergence_time(problem, inst, 3500, 1e-3, gain="constant", beta=10.0)
    assert t_exp < 0.6 * t_fixed


@pytest.mark.parametrize("bounds", [(-10.0, 10.0), (-np.inf, np.inf)])
def test_fixed_step_exp_schedule_divergence_is_a_failed_step(problems_by_formulation, bounds):
    """Forward Euler of (29) with tau = dt is unstable once tau beta exp(t) > 2.

    That is t > ln 2: detected, held.
    """
    problem = problems_by_formulation["projected"]
    instances = path(problem, 1500)
    lo, hi = bounds
    b = make("vprnn", problem, integrator="euler", gain="exp", delta_minus=lo, delta_plus=hi)
    steps = run(b, instances)
    assert all(np.isfinite(s.qdot).all() for s in steps)
    failed = [k for k, s in enumerate(steps) if s.status is Status.FAILED]
    assert failed, "the divergence went unnoticed"
    first = failed[0]
    assert math.log(2.0) < (first + 1) * DT < 1.2
    assert failed == list(range(first, len(steps)))  # held until reset
    for s in steps[first:]:
        assert s.reason.startswith("neural state diverged") and not s.qdot.any()
    assert all(s.ok for s in steps[:first])
    stable = int(math.log(2.0) / DT) - 1  # ticks with tau beta exp(t) < 2
    assert (
        max(s.info["kkt_residual"] for s in steps[30:stable]) < 1e-4 * np.abs(instances[0].l).max()
    )
    capped = run(
        make("vprnn", problem, integrator="euler", gain="capped", delta_minus=lo, delta_plus=hi),
        instances,
    )
    assert all(s.ok for s in capped)
    b.reset(problem, problem.q0)
    assert b.step(instances[0], DT).ok


def test_vprnn_singular_W_least_squares(problems_by_formulation):
    """paper on the trocar: W is singular.

    z (exact) and zdot (euler) are minimum-norm least-squares solutions.

    The exact flow's z = W^+ (l + delta) has no component along the null space
    of W; forward Euler's zdot = W^+ r has none either, so the random z0's
    null-space component stays as it was: no drift.
    """
    problem = problems_by_formulation["paper"]
    inst = problem.instance(problem.q0, 0.3)
    assert inst.diagnostics()["cond_W"] > 1e15
    _, sv, Vt = np.linalg.svd(inst.W)
    null = Vt[-1]
    assert sv[-1] < 1e-12 * sv[0]
    z0 = np.random.default_rng(1).standard_normal(inst.W.shape[0])  # init="random", seed=1
    for integrator, expected in (("exact", 0.0), ("euler", null @ z0)):
        b = make("vprnn", problem, integrator=integrator, init="random", seed=1)
        step = run(b, [inst] * 60)[-1]
        assert step.status is Status.SOLVED
        assert abs(null @ b.y - expected) < 1e-8 * np.linalg.norm(b.y)


def test_projection_keeps_qdot_in_the_box(problems_by_formulation):
    problem = problems_by_formulation["projected"]
    inst, x_eq = box_active(problem)
    lb, ub = inst.lb[:7], inst.ub[:7]
    for mode in ("output", "state"):
        step = run(make("vprnn", problem, projection=mode), [inst] * 40)[-1]
        assert np.all(step.qdot >= lb) and np.all(step.qdot <= ub)
        assert step.info["box_violation"] == 1 and step.status is Status.INACCURATE
        assert step.qdot[0] == lb[0]
    output = run(make("vprnn", problem, projection="output"), [inst] * 40)[-1]
    assert "clipped" in output.reason
    assert (
        np.abs(output.qdot - np.clip(x_eq, lb, ub)).max() < 1e-9
    )  # (29) ignores the box: clip of its answer


def test_projection_off_counts_violations(problems_by_formulation):
    problem = problems_by_formulation["projected"]
    inst, x_eq = box_active(problem)
    step = run(make("vprnn", problem, projection="off"), [inst] * 40)[-1]
    assert step.info["box_violation"] == 1
    assert step.info["box_excess"] == pytest.approx(inst.lb[0] - x_eq[0], rel=1e-6)
    assert step.status is Status.INACCURATE and "outside the joint box" in step.reason
    assert np.abs(step.qdot - x_eq).max() < 1e-9


def converged_rnn(problem, inst, name="rnn-shared", **settings):
    """The RNN after 200 s of neural time on a frozen instance.

    Its slowest mode has a ~6.5 s time constant.
    """
    b = make(name, problem, integrator="LSODA", rtol=1e-10, atol=1e-13, **settings)
    return b, run(b, [inst] * 40, 5.0)[-1]


@pytest.mark.parametrize("formulation", qpbench.FORMULATIONS_OF_22)
def test_rnn_matches_reference_once_converged(problems_by_formulation, formulation):
    problem = problems_by_formulation[formulation]
    inst = problem.instance(problem.q0, 0.3)
    b, step = converged_rnn(problem, inst)
    check_matches(step, reference(inst), b)
    assert 10.0 < b.converged_at < 200.0


@pytest.mark.parametrize("formulation", ["projected", "condensed"])
def test_rnn_solves_the_box_constrained_qp(problems_by_formulation, formulation):
    """Unlike (29), the projection network reaches the optimum of (22) with an active bound."""
    inst, _ = box_active(problems_by_formulation[formulation])
    b, step = converged_rnn(problems_by_formulation[formulation], inst)
    check_matches(step, reference(inst), b)
    assert step.info["box_violation"] == 0


def test_rnn_table1_weights_solve_the_reweighted_problem(problems_by_formulation):
    problem = problems_by_formulation["projected"]
    inst = problem.instance(
        problem.q0, 0.0
    )  # on the path (at t = 0.3 s, 6 mm behind it, Table I's box is infeasible)
    reweighted = replace(problem, weights={**problem.weights, **RNN_WEIGHTS}).instance(
        problem.q0, 0.0
    )
    assert not np.allclose(reweighted.P, inst.P)
    b, step = converged_rnn(problem, inst, name="rnn")  # Table I's RNN column is rnn's default
    check_matches(step, reference(reweighted), b)
    assert (
        b.settings["weights"] == "table1"
        and qpbench.backend("rnn-shared").settings["weights"] == "instance"
    )
    assert (
        b.converged_at <= 5.0
    )  # within the first 5 s period (rnn-shared needs more than 10 s: above)


def test_rnn_table1_weights_are_table_1s_rnn_column_and_keep_the_h0_0_baseline(
    problems_by_formulation,
):
    """h0 = 0.01, h1 = 0.01, h2 = 1, h4 = 1, k1 = 5, lambda = 0.5 (as alpha).

    h3, k2 the scenario's; h0 = 0 stays 0.
    """
    from qpbench.sim.harness import without_manipulability
    from qpbench.solvers.rnn import table1_weights

    weights = problems_by_formulation["projected"].weights
    assert table1_weights(weights) == {
        **weights,
        "h0": 0.01,
        "h1": 0.01,
        "h2": 1.0,
        "h4": 1.0,
        "k1": 5.0,
        "alpha": 0.5,
    }
    assert (
        table1_weights(without_manipulability(problems_by_formulation["projected"]).weights)["h0"]
        == 0.0
    )


def test_rnn_default_euler_is_the_same_network_as_lsoda(problems_by_formulation):
    """The default fixed-step RNN follows the adaptive solution of the same ODE.

    Its substeps come from |W|_F.
    """
    problem = problems_by_formulation["projected"]
    inst = problem.instance(problem.q0, 0.3)
    euler = make("rnn-shared", problem)
    lsoda = make("rnn-shared", problem, integrator="LSODA", rtol=1e-10, atol=1e-12)
    a = run(euler, [inst] * 20)[-1]
    run(lsoda, [inst] * 20)
    assert a.iterations == math.ceil(DT * 1e3 * np.linalg.norm(inst.W))
    assert np.abs(euler.y - lsoda.y).max() < 1e-3 * np.abs(lsoda.y).max()
    assert (
        a.status is Status.INACCURATE and a.info["kkt_residual"] > 1e-3
    )  # 20 ms is far from converged


def random_network(n, m, seed):
    """A random KKT pair W = [[P, -A^T], [A, 0]], l of (25), a box, and a state y0.

    The box has infinite entries.

    The box is tight, so that the projection clips entries from the first step on.
    """
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n))
    W = np.block([[rng.standard_normal((n, n)), -A.T], [A, np.zeros((m, m))]])
    l, y0 = 3.0 * rng.standard_normal(n + m), rng.standard_normal(n + m)
    lb, ub = -rng.uniform(0.05, 0.3, n), rng.uniform(0.05, 0.3, n)
    lb[-2:], ub[-1] = -np.inf, np.inf
    u = y0 - (W @ y0 - l)
    assert ((u[:n] < lb) | (u[:n] > ub)).sum() >= 2 and ((u[:n] > lb) & (u[:n] < ub)).any()
    return W, l, lb, ub, y0


def numpy_euler(backend, W, l, lb, ub, y0, t0, dt, substeps):
    """The RNN's numpy right-hand side integrated by ``network.integrate`` (forward Euler)."""
    free = np.full(W.shape[0] - lb.size, np.inf)
    rhs, _ = backend._dynamics(W, l, np.concatenate([lb, -free]), np.concatenate([ub, free]))
    return network.integrate(rhs, y0, t0, dt, "euler", substeps, 1e-6, 1e-9).y


@pytest.mark.parametrize("compile", [True, False])
@pytest.mark.parametrize("substeps", [1, CHUNK - 1, CHUNK, CHUNK + 1, 3 * CHUNK + 5])
def test_compiled_euler_is_the_numpy_euler(substeps, compile):
    """The generated-C Euler loop (and its SX fallback) lands on the numpy iterates.

    Clipped bounds included.
    """
    n, m = 9, 5
    W, l, lb, ub, y0 = random_network(n, m, seed=substeps)
    backend = RNN()
    dt = 1.0 / (backend.gain.beta * np.linalg.norm(W))  # stable even as one step
    euler = CompiledEuler(n, m, compile=compile)
    assert isinstance(euler.function, CompiledFunction if compile else SXFunction)
    h = dt / substeps
    got = euler(y0, W, l, lb, ub, h, backend.gain.sampled(0.0, h, substeps))
    expected = numpy_euler(backend, W, l, lb, ub, y0, 0.0, dt, substeps)
    assert np.abs(got - y0).max() > 0.1  # it moved
    assert np.abs(got - expected).max() < 1e-12 * np.abs(expected).max()


@pytest.mark.parametrize("kind", ["exp", "power"])
def test_compiled_euler_follows_a_varying_gain(kind):
    """gamma(t) sampled at the Euler times is the gain the numpy right-hand side sees.

    Sampled by Gain.sampled.
    """
    n, m, substeps, t0 = 6, 4, 2 * CHUNK + 3, 0.7
    W, l, lb, ub, y0 = random_network(n, m, seed=7)
    backend = RNN(gain=kind, beta=10.0)
    dt = 0.5 / (backend.gain(t0 + 1.0) * np.linalg.norm(W)) * substeps
    h = dt / substeps
    gains = backend.gain.sampled(t0, h, substeps)
    assert gains[-1] > gains[0]
    got = CompiledEuler(n, m)(y0, W, l, lb, ub, h, gains)
    expected = numpy_euler(backend, W, l, lb, ub, y0, t0, dt, substeps)
    assert np.abs(got - expected).max() < 1e-12 * np.abs(expected).max()


@pytest.mark.parametrize("codegen", [True, False])
def test_rnn_ticks_are_the_numpy_euler_network(problems_by_formulation, monkeypatch, codegen):
    """The rnn backend's state is the numpy forward-Euler network's.

    Tick after tick, with active bounds.

    ``QPBENCH_NO_CODEGEN`` switches it to the SX evaluation, with the same states.
    """
    if codegen:
        monkeypatch.delenv("QPBENCH_NO_CODEGEN", raising=False)
    else:
        monkeypatch.setenv("QPBENCH_NO_CODEGEN", "1")
    problem = problems_by_formulation["projected"]
    inst = problem.instance(problem.q0, 0.3)
    tight = np.full(7, 0.2)  # |qdot| <= 0.2 rad/s: the projection clips from the first substep
    inst = replace(
        inst,
        lb=np.r_[np.maximum(inst.lb[:7], -tight), inst.lb[7:]],
        ub=np.r_[np.minimum(inst.ub[:7], tight), inst.ub[7:]],
    )
    assert (np.abs(inst.l[:7]) > tight).sum() >= 3
    b = make("rnn-shared", problem)
    W, l, unbounded = inst.W, inst.l, np.full(inst.n, np.inf)
    y = free = np.zeros(W.shape[0])
    substeps = math.ceil(DT * 1e3 * np.linalg.norm(W))
    for k in range(4):
        step = b.step(inst, DT)
        y = numpy_euler(b, W, l, inst.lb, inst.ub, y, k * DT, DT, substeps)
        free = numpy_euler(b, W, l, -unbounded, unbounded, free, k * DT, DT, substeps)
        assert step.iterations == substeps
        assert np.abs(b.y - y).max() < 1e-12 * np.abs(y).max()
    assert isinstance(b._euler.function, CompiledFunction if codegen else SXFunction)
    assert np.abs(free - y).max() > 1e-3  # the bounds changed the trajectory


@pytest.mark.parametrize("name", ["vprnn", "rnn"])
def test_step_reports_residual_steps_time_and_convergence(problems_by_formulation, name):
    problem = problems_by_formulation["condensed"]
    inst = problem.instance(problem.q0, 0.3)
    b = make(name, problem)
    first, second = run(b, [inst] * 2)
    for s in (first, second):
        assert s.solve_time_us > 0 and s.iterations == s.info["inner_steps"] >= 1
        assert s.info["kkt_residual"] >= 0 and s.info["network_time"] > 0
        assert s.qdot.shape == (7,) and s.x.shape == (inst.n,)
    assert second.info["network_time"] == pytest.approx(2 * DT)
    b.reset(problem, problem.q0)
    again = b.step(inst, DT)
    assert again.info["kkt_residual"] == first.info["kkt_residual"]  # reset is a cold start


@pytest.mark.parametrize("name", ["vprnn", "rnn"])
def test_bad_instance_fails_one_tick_and_keeps_the_state(problems_by_formulation, name):
    problem = problems_by_formulation["projected"]
    inst = problem.instance(problem.q0, 0.3)
    P = inst.P.copy()
    P[1, 2] = np.nan
    lb = inst.lb.copy()
    lb[2] = inst.ub[2] + 1.0
    clean, dirty = make(name, problem), make(name, problem)
    expected = run(clean, [inst] * 4)[-1]
    run(dirty, [inst] * 2)
    for bad, word in (
        (replace(inst, P=P), "P has non-finite"),
        (replace(inst, lb=lb), r"lb > ub at x\[2\]"),
    ):
        step = dirty.step(bad, DT)
        assert step.status is Status.FAILED and not step.qdot.any()
        assert step.reason.startswith("bad instance") and re.search(word, step.reason)
    after = run(dirty, [inst] * 2)[-1]
    assert np.array_equal(after.x, expected.x)  # the network went on as if the bad ticks never came


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan")])
def test_bad_period_is_a_failed_step(problems_by_formulation, dt):
    problem = problems_by_formulation["projected"]
    step = make("vprnn", problem).step(problem.instance(problem.q0, 0.0), dt)
    assert step.status is Status.FAILED and "dt" in step.reason and not step.qdot.any()
