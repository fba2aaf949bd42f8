"""Problem (22), the KKT system (25) and the numerical properties of the formulations."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import qpsolvers

import qpbench
from qpbench.backends.solution import check_instance

VEC_I = np.eye(3).ravel(order="F")  # vec(I_n), column-major


def on_trocar(problem, q, t=0.0, insertion=0.12):
    """The problem with the trocar moved onto the shaft at ``q`` (E_rcm = 0)
    and the trajectory shifted so that X_d(t) is 2 mm from the tip (no bound active)."""
    out = problem.kinematics(q, problem.rcm)
    axis = (out["tip"] - out["wrist"]) / problem.kinematics.d
    X_d, _ = problem.target(t)
    trajectory = replace(
        problem.trajectory, center=problem.trajectory.center + out["tip"] + 2e-3 - X_d
    )
    return replace(problem, rcm=out["tip"] - insertion * axis, trajectory=trajectory)


def configurations(problem, count, seed, spread=0.3):
    rng = np.random.default_rng(seed)
    return problem.q0 + rng.uniform(-spread, spread, size=(count, 7))


def equality_solution(inst):
    """Minimizer of the equality-constrained QP (bounds dropped), by an independent solver."""
    solution = qpsolvers.solve_problem(
        qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b),
        solver="proxqp",
        eps_abs=1e-12,
        eps_rel=0,
    )
    assert solution.found
    return solution


def test_shapes_per_formulation(problems_by_formulation):
    expected = {
        "paper": (16, 15, 31),
        "projected": (16, 14, 30),
        "condensed": (7, 5, 12),
        "soft": (10, 5, 15),
        "hierarchy": (7, 5, 12),
        "vfi": (11, 4, 15),
    }
    for formulation, problem in problems_by_formulation.items():
        inst = problem.instance(problem.q0, 0.0)
        n, m, nz = expected[formulation]
        assert inst.P.shape == (n, n) and inst.A.shape == (m, n) and inst.W.shape == (nz, nz)
        assert inst.lb.shape == inst.ub.shape == (n,)


def test_W_has_the_block_structure_of_25(problems_by_formulation):
    """Every block of W and l as printed under (25), built here independently."""
    for formulation in ("paper", "projected"):
        problem = problems_by_formulation[formulation]
        w = problem.weights
        inst = problem.instance(configurations(problem, 1, 3)[0], 0.7)
        J = inst.J
        Jr = inst.J_rcm if formulation == "paper" else inst.N.T @ inst.J_rcm
        v_rcm = inst.v_rcm if formulation == "paper" else inst.N.T @ inst.v_rcm
        K = np.kron(np.eye(3), J @ J.T)
        m, r = 7, Jr.shape[0]
        blocks = [
            [
                w["h1"] * np.eye(m) + w["h2"] * J.T @ J + w["h3"] * Jr.T @ Jr,
                -w["h0"] * inst.JdH,
                -J.T,
                -Jr.T,
                np.zeros((m, 9)),
            ],
            [-w["h0"] * inst.JdH.T, w["h4"] * K @ K, np.zeros((9, 3)), np.zeros((9, r)), -K],
            [J, np.zeros((3, 9)), np.zeros((3, 3)), np.zeros((3, r)), np.zeros((3, 9))],
            [Jr, np.zeros((r, 9)), np.zeros((r, 3)), np.zeros((r, r)), np.zeros((r, 9))],
            [np.zeros((9, m)), K, np.zeros((9, 3)), np.zeros((9, r)), np.zeros((9, 9))],
        ]
        np.testing.assert_allclose(inst.W, np.block(blocks), atol=1e-12)
        l11 = w["h2"] * J.T @ inst.v_d + w["h3"] * Jr.T @ v_rcm
        l12 = w["h4"] * K @ VEC_I
        np.testing.assert_allclose(
            inst.l, np.concatenate([l11, l12, inst.v_d, v_rcm, VEC_I]), atol=1e-12
        )


def test_v_d_and_v_rcm_are_equation_20(sinusoid):
    q, t = configurations(sinusoid, 1, 5)[0], 1.3
    inst = sinusoid.instance(q, t)
    X_d, Xd_dot = sinusoid.target(t)
    np.testing.assert_allclose(inst.v_d, -sinusoid.weights["k1"] * (inst.tip - X_d) + Xd_dot)
    np.testing.assert_allclose(inst.v_rcm, -sinusoid.weights["k2"] * inst.rcm_error)


def test_kkt_solution_satisfies_W_z_equals_l(problems_by_formulation):
    """At the solution of the equality-constrained QP, W z = l with lambda = -y.

    qpsolvers' sign.
    """
    for formulation, problem in problems_by_formulation.items():
        problem = on_trocar(problem, problem.q0) if formulation == "paper" else problem
        inst = (
            problem.instance(problem.q0 + 0.01, 0.5)
            if formulation != "paper"
            else problem.instance(problem.q0, 0.5)
        )
        solution = equality_solution(inst)
        z = np.concatenate([solution.x, -solution.y])
        assert np.linalg.norm(inst.W @ z - inst.l) < 1e-8, formulation
        if formulation != "paper":  # W nonsingular: its solve gives the same z
            np.testing.assert_allclose(np.linalg.solve(inst.W, inst.l), z, atol=1e-7)


def test_formulations_agree_on_the_trocar(problems_by_formulation):
    """Same qdot from the three formulations where E_rcm = 0 and no bound is active."""
    for q in configurations(problems_by_formulation["paper"], 10, 11):
        qdots = {}
        # soft relaxes the tip rows: tests/integration/test_soft.py
        for formulation in qpbench.FORMULATIONS_OF_22:
            problem = problems_by_formulation[formulation]
            inst = on_trocar(problem, q, t=2.0).instance(q, 2.0)
            qdot = equality_solution(inst).x[:7]
            assert np.all(qdot > inst.lb[:7]) and np.all(qdot < inst.ub[:7])
            qdots[formulation] = qdot
        np.testing.assert_allclose(qdots["paper"], qdots["projected"], atol=1e-7)
        np.testing.assert_allclose(qdots["condensed"], qdots["projected"], atol=1e-7)


def test_condensed_equals_projected_off_the_trocar(problems_by_formulation):
    for q in configurations(problems_by_formulation["projected"], 10, 13, spread=0.05):
        projected = problems_by_formulation["projected"].instance(q, 1.0)
        condensed = problems_by_formulation["condensed"].instance(q, 1.0)
        assert np.linalg.norm(projected.rcm_error) > 1e-4
        x_p, x_c = equality_solution(projected).x, equality_solution(condensed).x
        np.testing.assert_allclose(x_c, x_p[:7], atol=1e-7)
        np.testing.assert_allclose(
            x_p[7:], np.linalg.inv(projected.J @ projected.J.T).ravel(order="F"), atol=1e-7
        )


def test_paper_form_on_the_trocar_is_consistent_but_W_is_singular(problems_by_formulation):
    problem = problems_by_formulation["paper"]
    for q in configurations(problem, 10, 17):
        inst = on_trocar(problem, q).instance(q, 0.0)
        d = inst.diagnostics()
        assert d["rcm_error_mm"] < 1e-9
        sv_rcm = np.linalg.svd(inst.J_rcm, compute_uv=False)
        assert sv_rcm[1] > 1e-2 and sv_rcm[2] < 1e-12 * sv_rcm[0]  # J_rcm has rank 2 on the trocar
        assert np.linalg.matrix_rank(np.vstack([inst.J, inst.J_rcm]), tol=1e-10) == 5
        assert d["rank_A"] == 14 and d["rows_A"] == 15
        assert d["consistent"]
        assert d["cond_W"] > 1e14


def test_paper_form_off_the_trocar_is_inconsistent(problems_by_formulation):
    """Off the trocar [J_T; J_rcm] keeps rank 5 of 6 and A x = b has no solution."""
    problem = problems_by_formulation["paper"]
    for q in configurations(problem, 10, 19, spread=0.05):
        out = problem.kinematics(q, problem.rcm)
        axis = (out["tip"] - out["wrist"]) / problem.kinematics.d
        shifted = replace(
            problem, rcm=out["tip"] - 0.12 * axis + 1e-3 * out["N"][:, 0]
        )  # 1 mm off the shaft
        inst = shifted.instance(q, 0.0)
        d = inst.diagnostics()
        assert abs(d["rcm_error_mm"] - 1.0) < 1e-9
        assert np.linalg.matrix_rank(np.vstack([inst.J, inst.J_rcm]), tol=1e-10) == 5
        assert not d["consistent"] and d["eq_residual"] > 1e-6


def test_projected_and_condensed_are_well_posed_off_the_trocar(problems_by_formulation):
    for formulation in ("projected", "condensed"):
        problem = problems_by_formulation[formulation]
        for q in configurations(problem, 10, 23, spread=0.05):
            inst = problem.instance(q, 0.0)
            d = inst.diagnostics()
            assert d["rcm_error_mm"] > 0.1
            assert d["rank_A"] == d["rows_A"] and d["consistent"]
            assert d["cond_W"] < 1e9


def test_P_is_positive_semidefinite_with_table_I_weights(problems_by_formulation):
    problem = problems_by_formulation["projected"]
    rng = np.random.default_rng(29)
    eigenvalues = [
        problem.instance(q, 0.0).diagnostics()["min_eig_P"]
        for q in rng.uniform(0.9 * problem.q_min, 0.9 * problem.q_max, size=(200, 7))
    ]
    assert min(eigenvalues) > -1e-9


def test_box_is_the_merged_omega(sinusoid):
    q = sinusoid.q_max - 0.01
    lo, hi = sinusoid.box(q)
    alpha = sinusoid.weights["alpha"]
    np.testing.assert_allclose(hi, np.minimum(sinusoid.qd_max, alpha * 0.01))
    np.testing.assert_allclose(lo, np.maximum(-sinusoid.qd_max, alpha * (sinusoid.q_min - q)))


def test_euler_step_inside_the_box_keeps_joint_limits(sinusoid):
    """alpha * dt <= 1, so q + dt * qdot stays inside [q_min, q_max] for any qdot in Omega."""
    rng = np.random.default_rng(31)
    for q in rng.uniform(sinusoid.q_min, sinusoid.q_max, size=(500, 7)):
        lo, hi = sinusoid.box(q)
        for qdot in (lo, hi, rng.uniform(lo, hi)):
            q_next = q + sinusoid.dt * qdot
            assert np.all(q_next >= sinusoid.q_min - 1e-15) and np.all(
                q_next <= sinusoid.q_max + 1e-15
            )


def test_box_beyond_a_limit_asks_to_come_back(sinusoid):
    q = sinusoid.q_max + 1.0  # far beyond: the raw bounds cross
    lo, hi = sinusoid.box(q)
    assert np.all(lo <= hi) and np.all(hi < 0)


def test_condensed_reports_a_singular_configuration(problems_by_formulation):
    problem = problems_by_formulation["condensed"]
    with pytest.raises(qpbench.SingularConfiguration, match="singular"):
        problem.instance(np.zeros(7), 0.0)  # arm stretched upright: J_T has rank 2


def test_instance_rejects_bad_state(sinusoid):
    with pytest.raises(ValueError, match="7 finite joint angles"):
        sinusoid.instance(np.full(7, np.nan), 0.0)
    with pytest.raises(ValueError, match="7 finite joint angles"):
        sinusoid.instance(np.r_[sinusoid.q0[:6], np.inf], 0.0)
    with pytest.raises(ValueError, match="7 finite joint angles"):
        sinusoid.instance(np.zeros(6), 0.0)
    with pytest.raises(ValueError, match="finite time"):
        sinusoid.instance(sinusoid.q0, np.nan)


def test_compiled_target_is_the_scenario_trajectory():
    """X_d(t), dX_d/dt evaluated in the compiled graph equal :class:`Trajectory` in numpy.

    Both kinds.
    """
    for name in ("sinusoid", "circle", "sinusoid_offset"):
        problem = qpbench.load_problem(name)
        for t in (0.0, 0.37, 4.1, 9.99):
            inst, (X_d, Xd_dot) = problem.instance(problem.q0, t), problem.target(t)
            np.testing.assert_allclose(inst.X_d, X_d, atol=1e-14, rtol=0)
            v_d = -problem.weights["k1"] * (inst.tip - X_d) + Xd_dot  # (20) with numpy's target
            np.testing.assert_allclose(inst.v_d, v_d, atol=1e-13, rtol=0)


def test_certified_exactly_when_P_is_positive_definite(problems_by_formulation):
    """The compiled convexity margin (LDL^T pivots) against numpy's eigenvalues.

    With h0 up to non-convexity.
    """
    rng = np.random.default_rng(41)
    seen = set()
    for formulation in ("paper", "projected"):
        base = problems_by_formulation[formulation]
        for h0 in (0.0, 0.1, 1e3, 1e5):
            problem = replace(base, weights={**base.weights, "h0": h0})
            for q in configurations(problem, 15, seed=int(rng.integers(1 << 31))):
                inst = problem.instance(q, 0.0)
                smallest = np.linalg.eigvalsh(inst.P).min() / (1 + np.abs(np.diag(inst.P)).max())
                if abs(smallest) > 1e-6:  # clear cases: certified iff positive definite
                    assert inst.certified() == (smallest > 0), (formulation, h0, smallest)
                    seen.add(inst.certified())
                reason = check_instance(inst)
                assert (reason == "") == (smallest > -1e-9) or not inst.certified()
    assert seen == {True, False}  # both outcomes occurred


def test_replaced_instance_is_not_certified(sinusoid):
    """``dataclasses.replace`` drops the certificate.

    The backends check such an instance themselves.
    """
    inst = sinusoid.instance(sinusoid.q0, 0.0)
    assert inst.certified() and check_instance(inst) == ""
    bad = replace(inst, P=-inst.P)
    assert not bad.certified() and "non-convex" in check_instance(bad)
    assert bad.layout()[:4] == inst.layout()[:4]  # sizes and finite bounds
    assert (
        bad.layout().P_mask().all() and bad.layout().A_mask().all()
    )  # not built by the problem: dense


def test_layout_patterns_hold_every_nonzero(problems_by_formulation):
    """The structural patterns of P and A cover every nonzero at random states.

    CasADi's sparsity.
    """
    for problem in problems_by_formulation.values():
        layout = problem.instance(problem.q0, 0.0).layout()
        assert not layout.A_mask().all()  # (22) has structural zeros: the zero blocks of A
        for q in configurations(problem, 20, seed=43):
            inst = problem.instance(q, 1.3)
            assert inst.layout() is layout
            assert not (inst.P[~layout.P_mask()]).any() and not (inst.A[~layout.A_mask()]).any()


def test_psi_rows_are_the_vec_identity(sinusoid):
    """The psi rows of A: (I kron J J^T) psi = vec(J J^T Psi), the constraint of (19)."""
    inst = sinusoid.instance(sinusoid.q0, 0.0)
    K = inst.A[-9:, 7:]
    Psi = np.random.default_rng(37).normal(size=(3, 3))
    np.testing.assert_allclose(
        K @ Psi.ravel(order="F"), (inst.J @ inst.J.T @ Psi).ravel(order="F"), atol=1e-12
    )
    np.testing.assert_allclose(
        K @ np.linalg.inv(inst.J @ inst.J.T).ravel(order="F"), VEC_I, atol=1e-12
    )


def test_compiled_and_sx_evaluation_agree(monkeypatch, problems_by_formulation):
    """The generated C code and CasADi's SX virtual machine give the same instance."""
    monkeypatch.setenv("QPBENCH_NO_CODEGEN", "1")
    for formulation, compiled in problems_by_formulation.items():
        interpreted = compiled.with_formulation(formulation)
        assert (
            type(interpreted.evaluator).__name__ == "SXFunction"
            and type(compiled.evaluator).__name__ == "CompiledFunction"
        )
        q = compiled.q0 + 0.02
        a, b = compiled.instance(q, 0.4), interpreted.instance(q, 0.4)
        for name in ("P", "q", "A", "b", "lb", "ub", "J", "J_rcm", "JdH", "N", "tip", "rcm_error"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-12, err_msg=name)


def test_box_matches_the_instance_bounds(sinusoid):
    q = sinusoid.q_max - np.linspace(0.001, 0.2, 7)
    lo, hi = sinusoid.box(q)
    inst = sinusoid.instance(q, 0.0)
    np.testing.assert_allclose(inst.lb[:7], lo)
    np.testing.assert_allclose(inst.ub[:7], hi)
    assert np.all(np.isinf(inst.lb[7:])) and np.all(np.isinf(inst.ub[7:]))
