"""Tolerance suite of the QP backends and checks of the null-space baseline (issue 3).

Instances (built once per module): 120 seeded states on the trocar along the
sinusoid (|E_rcm| < 1e-12 m, :func:`trocar_states`), 30 of them moved
2-5 mm off the trocar, 30 with a joint limit just ahead of the motion so that
``alpha (q_lim - q)`` binds, and 15 with the tip target 0.3 m away, beyond
what the joint box allows (infeasible, certified by HiGHS); every state in
each formulation.  The reference is Clarabel at 1e-10 polished by an exact
KKT solve on its active set, checked against the KKT system (25) where no
bound is active.  ``paper`` instances off the trocar have inconsistent
equalities and no reference: there, and on the infeasible ones, each backend
must report failure or inaccuracy as documented in docs/backends.md.

``vfi`` (issue 25) runs beside the formulations of (22), without its default
acceleration bounds so that its box is theirs: its RCM inequality row is
inactive on the trocar and binds off it, and its tip slack makes the ``fast``
cases feasible (they have a reference there).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
import pytest
import qpsolvers
import scipy.linalg
import scipy.optimize

import qpbench
from qpbench.backends.base import PRESETS, Status

from qpbench.backends import solution
from qpbench.backends import sparsity
from states import project_to_trocar, trocar_states
from qpbench.solvers import nullspace

REGISTRY = qpbench.registry()
QP_BACKENDS = sorted(name for name, factory in REGISTRY.available.items() if factory.is_qp)
EXPECTED = {
    "qpsolvers:osqp",
    "qpsolvers:proxqp",
    "qpsolvers:clarabel",
    "osqp-native",
    "proxsuite-native",
    "clarabel-native",
    "daqp-native",
    "daqp-compiled",
    "nullspace",
    "qpsolvers:daqp",
}
#: The formulations of the suite: (22)'s and ``vfi`` (:func:`suite_problem`).
SUITE = (*qpbench.FORMULATIONS_OF_22, "vfi")
#: Formulations with a tip slack: every case, ``fast`` included, has a solution.
SLACKED = ("vfi",)
SEED = 2024
N_ON, N_OFF, N_LIMIT, N_FAST = 120, 30, 30, 15
SOLVED_FACTOR = 10  # qdot tolerance of a solved step, per unit of accuracy (docs/backends.md)
FAR = 0.3  # m from the tip to its target in the 'fast' cases: |v_d| = k1 FAR = 1.5 m/s

#: Where a backend may fail on instances that have a solution: why, and on at most which fraction of
#: the steps (measured: 28 of 150 and 1 of 150; docs/backends.md).
KNOWN_FAILURES = {
    # Goldfarb-Idnani needs linearly independent active constraints; paper's A has rank 14 of 15
    # rows.
    ("qpsolvers:quadprog", "paper"): ("rank-deficient equality constraints", 0.25),
    # ProxQP's infeasibility test (eps_primal_inf = 1e-4, not settable through qpsolvers) fires at
    # iteration 0 on a paper instance with an active bound; proxsuite-native sets it to 1e-8.
    ("qpsolvers:proxqp", "paper"): ("false primal infeasibility", 0.02),
    # casadi's DAQP (the compiled tick's) has no eq_reduction: every setup on paper's rank-14
    # equalities fails.
    ("daqp-compiled", "paper"): ("overdetermined initial active set", 1.0),
}
#: Outcomes on ``paper`` instances off the trocar (inconsistent equalities), per backend
#: (docs/backends.md).
PAPER_OFF = {
    "qpsolvers:clarabel": {Status.FAILED},
    "clarabel-native": {Status.FAILED},
    "proxsuite-native": {Status.FAILED},
    "qpsolvers:quadprog": {Status.FAILED},
}
PAPER_OFF_DEFAULT = {Status.FAILED, Status.INACCURATE}


@dataclass(frozen=True)
class Case:
    """One instance, its reference solution and what kind of state it is."""

    label: str  # "on", "off", "limit", "fast"
    problem: qpbench.Problem
    inst: qpbench.Instance
    ref: np.ndarray | None  # reference x; None where (22) has no solution (paper off the trocar)
    active: int  # bounds active at the reference
    inconsistency: float  # lower bound of |A x - b|_inf over all x (0 where A x = b is consistent)


def reference(inst: qpbench.Instance) -> tuple[np.ndarray, int] | None:
    """High-accuracy x: Clarabel at 1e-10, then the exact KKT solve on its active set.

    The KKT system with the active bounds pinned is solved by least squares
    (it is singular for ``paper``, where x is still unique: P > 0); the
    solution is checked for feasibility, multiplier signs and agreement with
    Clarabel.  None when Clarabel finds no solution.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sparse conversion, and the status of infeasible instances
        sol = qpsolvers.solve_problem(
            solution.qp_problem(inst),
            "clarabel",
            tol_feas=1e-10,
            tol_gap_abs=1e-10,
            tol_gap_rel=1e-10,
        )
    if not sol.found:
        return None
    P, q, A, b, lb, ub = inst.P, inst.q, inst.A, inst.b, inst.lb, inst.ub
    n, m = P.shape[0], A.shape[0]
    lower, upper = np.abs(sol.x - lb) < 1e-7, np.abs(sol.x - ub) < 1e-7
    active = lower | upper
    E = np.eye(n)[active]
    K = np.block(
        [[P, A.T, E.T], [A, np.zeros((m, m + len(E)))], [E, np.zeros((len(E), m + len(E)))]]
    )
    rhs = np.concatenate([-q, b, np.where(lower, lb, ub)[active]])
    z = equilibrated_lstsq(K, rhs) if inst.formulation in SLACKED else _lstsq(K, rhs)
    x, z_active = z[:n], z[n + m :]
    assert np.abs(A @ x - b).max() < 1e-10, "reference infeasible"
    assert np.all(x >= lb - 1e-10) and np.all(x <= ub + 1e-10), "reference outside the box"
    assert np.all(np.where(lower[active], z_active, -z_active) <= 1e-9), (
        "active bound with the wrong multiplier sign"
    )
    assert np.abs(x - sol.x).max() < 1e-6, "polished reference far from Clarabel's"
    return np.clip(x, lb, ub), int(active.sum())


def _lstsq(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(K, rhs, rcond=1e-13)[0]


def equilibrated_lstsq(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``K z = rhs`` by least squares on ``S K S``, S the inverse square roots of K's row maxima,
    with one step of iterative refinement.

    The tip slack's weight (w_tip = 1e7 beside the inequality slack's 1) spreads K's singular
    values beyond the cut-off of :func:`_lstsq`; the symmetric scaling gathers them.
    """
    scale = 1.0 / np.sqrt(np.abs(K).max(axis=1))
    scaled = scale[:, None] * K * scale
    y = _lstsq(scaled, scale * rhs)
    y += _lstsq(scaled, scale * rhs - scaled @ y)
    return scale * y


def vfi_row_residual(c: Case) -> float:
    """``row qdot - rate`` of ``vfi``'s RCM inequality at the reference (0 where it binds)."""
    nq = c.inst.nq
    return float(c.inst.A[3, :nq] @ c.ref[:nq] - c.inst.b[3])


def inconsistency(inst: qpbench.Instance) -> float:
    """Lower bound of ``|A x - b|_inf`` over every x.

    ``|w^T b| / |w|_1`` for w in the left null space of A.

    For any x, ``|w^T b| = |w^T (b - A x)| <= |w|_1 |A x - b|_inf``.
    """
    U, s, _ = np.linalg.svd(inst.A)
    rank = int(np.sum(s > 1e-10 * s[0]))
    bounds = [abs(w @ inst.b) / np.abs(w).sum() for w in U[:, rank:].T]
    return max(bounds, default=0.0)


def off_trocar(
    problem: qpbench.Problem, q: np.ndarray, mm: float, rng: np.random.Generator
) -> np.ndarray:
    """q moved about ``mm`` millimetres off the trocar, normal to the shaft."""
    kin = problem.kinematics(q, problem.rcm)
    axis = (kin["tip"] - kin["wrist"]) / np.linalg.norm(kin["tip"] - kin["wrist"])
    d = rng.standard_normal(3)
    d -= axis * (d @ axis)
    return q + np.linalg.lstsq(kin["J_rcm"], 1e-3 * mm * d / np.linalg.norm(d), rcond=1e-10)[0]


def limit_ahead(problem: qpbench.Problem, q: np.ndarray, free: np.ndarray) -> qpbench.Problem:
    """``problem`` with a joint limit just ahead of the motion ``free``.

    So that alpha (q_lim - q) binds.

    The joint is the fastest of joints 1-6 in ``free`` (qdot without that
    limit); the limit is put where the box allows half of its speed.
    """
    j = int(np.argmax(np.abs(free[:6])))
    limits = (problem.q_max if free[j] > 0 else problem.q_min).copy()
    limits[j] = q[j] + 0.5 * free[j] / problem.weights["alpha"]
    return replace(problem, **{"q_max" if free[j] > 0 else "q_min": limits})


def far_target(
    problem: qpbench.Problem, rng: np.random.Generator, distance: float
) -> qpbench.Problem:
    """``problem`` with the tip trajectory moved ``distance`` m away, so that v_d (20) is large."""
    d = rng.standard_normal(3)
    center = problem.trajectory.center + distance * d / np.linalg.norm(d)
    return replace(problem, trajectory=replace(problem.trajectory, center=center))


def limit_cases(base: qpbench.Problem, states: list, count: int) -> list[tuple]:
    """The first ``count`` states where a joint limit put ahead of the motion binds.

    And where (22) stays feasible.
    """
    condensed = base.with_formulation("condensed")
    found = []
    for q, t in states:
        problem = limit_ahead(base, q, reference(condensed.instance(q, t))[0])
        solved = reference(
            replace(problem, formulation="condensed", evaluator=condensed.evaluator).instance(q, t)
        )
        if solved is not None and solved[1] > 0:
            found.append(("limit", problem, q, t))
        if len(found) == count:
            return found
    raise AssertionError(
        f"only {len(found)} limit cases with an active bound among {len(states)} states"
    )


def suite_problem(problem: qpbench.Problem, formulation: str, evaluator) -> qpbench.Problem:
    """``problem`` in ``formulation`` with its compiled ``evaluator``; ``vfi`` without its
    acceleration bounds (the box of the formulations of (22))."""
    bounds = False if formulation == "vfi" else problem.acceleration_bounds
    return replace(
        problem, formulation=formulation, evaluator=evaluator, acceleration_bounds=bounds
    )


@lru_cache(maxsize=1)
def build_cases() -> dict[str, list[Case]]:
    """Every case of the suite, per formulation (cached: built once per session)."""
    base = qpbench.load_problem("sinusoid")
    rng = np.random.default_rng(SEED)
    states = trocar_states(base, N_ON, seed=SEED)
    variants: list[tuple[str, qpbench.Problem, np.ndarray, float]] = [
        ("on", base, q, t) for q, t in states
    ]
    variants += [
        ("off", base, off_trocar(base, q, rng.uniform(2, 5), rng), t) for q, t in states[:N_OFF]
    ]
    variants += limit_cases(base, states[N_OFF:], N_LIMIT)
    variants += [("fast", far_target(base, rng, FAR), q, t) for q, t in states[:N_FAST]]
    cases: dict[str, list[Case]] = {}
    for formulation in SUITE:
        evaluator = base.with_formulation(formulation).evaluator
        cases[formulation] = []
        for label, problem, q, t in variants:
            problem = suite_problem(problem, formulation, evaluator)
            inst = problem.instance(q, t)
            bad = inconsistency(inst)
            feasible = bad < 1e-9 and (label != "fast" or formulation in SLACKED)
            solved = reference(inst) if feasible else None
            ref, active = solved if solved is not None else (None, 0)
            cases[formulation].append(Case(label, problem, inst, ref, active, bad))
    return cases


@pytest.fixture(scope="module")
def cases() -> dict[str, list[Case]]:
    return build_cases()


NATIVES = ("osqp-native", "proxsuite-native", "clarabel-native", "daqp-native")
#: Backends keeping a solver across ticks (warm-started): the natives and the compiled tick.
PERSISTENT = (*NATIVES, "daqp-compiled")
DT = 1e-3


def fresh(name: str, case: Case, **settings) -> qpbench.Backend:
    """Backend ``name`` reset for ``case``'s problem and state."""
    backend = qpbench.backend(name, **settings)
    backend.reset(case.problem, case.inst.q_state)
    return backend


# ----------------------------------------------------------------- discovery
def test_expected_backends_are_available():
    names = set(REGISTRY.names())
    assert EXPECTED <= names, (
        f"missing {sorted(EXPECTED - names)}; unavailable: {REGISTRY.unavailable}"
    )
    assert {f"qpsolvers:{s}" for s in qpsolvers.available_solvers} <= names
    assert EXPECTED - {"nullspace"} <= set(QP_BACKENDS) and "nullspace" not in QP_BACKENDS
    assert not EXPECTED & set(REGISTRY.unavailable), REGISTRY.unavailable


def test_unknown_names_settings_and_presets_are_clear_errors():
    with pytest.raises(ValueError, match="unknown backend 'no-such-solver'"):
        qpbench.backend("no-such-solver")
    with pytest.raises(ValueError, match="unknown settings \\['eps'\\]"):
        qpbench.backend("osqp-native", eps=1e-3)
    with pytest.raises(ValueError, match="unknown preset 'ultra'"):
        qpbench.backend("proxsuite", preset="ultra")


# ------------------------------------------------------- the instances themselves
def test_instances_cover_what_the_suite_claims(cases):
    for formulation, group in cases.items():
        by = {
            label: [c for c in group if c.label == label]
            for label in ("on", "off", "limit", "fast")
        }
        assert len(by["on"]) >= 100
        assert all(
            np.linalg.norm(c.inst.rcm_error) < 1e-12 for c in by["on"] + by["limit"] + by["fast"]
        )
        assert all(1e-3 < np.linalg.norm(c.inst.rcm_error) < 8e-3 for c in by["off"])
        assert all(c.ref is not None for c in by["on"] + by["limit"])
        if formulation in SLACKED:  # a solution everywhere; the RCM row binds off the trocar
            assert all(c.ref is not None for c in group)
            binding = [abs(vfi_row_residual(c)) < 1e-9 for c in by["off"]]
            assert sum(binding) >= N_OFF // 4  # measured: 10 of 30
            # the limits were put ahead of condensed's motion, not vfi's: 8 of 30 bind
            assert sum(c.active >= 1 for c in by["limit"]) >= N_LIMIT // 4
            continue
        assert all(c.active >= 1 for c in by["limit"])
        if (
            formulation == "paper"
        ):  # inconsistent off the trocar, well above the mid and high accuracies
            assert all(c.ref is None and c.inconsistency > 1e-5 for c in by["off"])
            assert max(c.inconsistency for c in by["off"]) > 1e-3
        else:
            assert all(c.ref is not None and c.inconsistency == 0 for c in by["off"])
        for c in by["fast"]:  # no x at all satisfies A x = b inside the box: HiGHS, independently
            i = c.inst
            lp = scipy.optimize.linprog(
                np.zeros(i.n), A_eq=i.A, b_eq=i.b, bounds=list(zip(i.lb, i.ub))
            )
            assert lp.status == 2, f"{formulation} fast case is feasible: {lp.message}"


def test_reference_solves_the_kkt_system_25(cases):
    """Where no bound is active the reference is the solution of W z = l (25), by least squares."""
    checked = 0
    for group in cases.values():
        for c in group:
            if c.ref is not None and c.active == 0:
                z = np.linalg.lstsq(c.inst.W, c.inst.l, rcond=None)[0]
                assert np.abs(z[: c.inst.n] - c.ref).max() < 1e-8
                checked += 1
    assert (
        checked >= 3 * (N_ON + N_OFF) - N_OFF
    )  # every on- and off-trocar case that has a solution


# ------------------------------------------------------------ tolerance suite
@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("formulation", SUITE)
@pytest.mark.parametrize("name", QP_BACKENDS)
def test_qdot_and_residual_within_tolerance(cases, name, formulation, preset):
    """Every instance with a solution: qdot within the backend's tolerance.

    And the primal residual within its accuracy.

    The tolerance is ``backend.tolerance`` (100 x accuracy) for every step
    that did not fail, and ``SOLVED_FACTOR`` x accuracy for the steps
    reported solved (measured: |qdot - ref| <= 2.5 max(residuals, gap)).

    Each instance is solved after a reset and, for the persistent backends,
    a second time through their in-place update and warm start.
    """
    steps = 2 if name in PERSISTENT else 1
    problems, failures = [], 0
    for k, c in enumerate(cases[formulation]):
        if c.ref is None:
            continue
        backend = fresh(name, c, preset=preset)
        for s in [backend.step(c.inst, DT) for _ in range(steps)]:
            where = f"case {k} ({c.label}): {s.status.value}"
            if s.status is Status.FAILED:
                assert s.reason and not s.qdot.any()
                failures += 1
                if (name, formulation) not in KNOWN_FAILURES:
                    problems.append(f"{where}, {s.reason}")
                continue
            error = np.abs(s.qdot - c.ref[:7]).max()
            tol = (
                SOLVED_FACTOR * backend.accuracy if s.status is Status.SOLVED else backend.tolerance
            )
            if error > tol or s.primal_residual > backend.accuracy:
                problems.append(
                    f"{where}, |qdot - ref| = {error:.1e} (tol {tol:.0e}), "
                    f"primal residual {s.primal_residual:.1e} (accuracy {backend.accuracy:.0e})"
                )
            assert s.status is Status.SOLVED or s.reason
            assert (
                s.dual_residual is not None
                and s.duality_gap is not None
                and s.x.shape == (c.inst.n,)
            )
    assert not problems, f"{name} {formulation} {preset}: {len(problems)} bad steps:\n" + "\n".join(
        problems[:10]
    )
    _, rate = KNOWN_FAILURES.get((name, formulation), ("", 0.0))
    solvable = sum(c.ref is not None for c in cases[formulation])
    assert failures <= rate * solvable * steps, f"{failures} failures of {solvable * steps} steps"


# --------------------------------------------- instances without a solution
@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("name", QP_BACKENDS)
def test_instances_without_solution_are_never_solved(cases, name, preset):
    """paper off the trocar and tasks beyond the joint box: failed or flagged.

    Off the trocar the equalities are inconsistent.
    """
    for formulation, group in cases.items():
        for k, c in enumerate(group):
            if c.ref is not None:
                continue
            backend = fresh(name, c, preset=preset)
            s = backend.step(c.inst, DT)
            where = (
                f"{name} {preset} {formulation} case {k} ({c.label}, inconsistency "
                f"{c.inconsistency:.1e})"
            )
            assert s.status is Status.SOLVED or s.reason, where
            if s.status is Status.FAILED:
                assert not s.qdot.any(), where
            if c.label == "fast":
                assert s.status is Status.FAILED, f"{where}: {s.status.value} {s.reason}"
            elif (
                c.inconsistency > backend.accuracy
            ):  # no x has a primal residual below the accuracy
                assert s.status in PAPER_OFF.get(name, PAPER_OFF_DEFAULT), (
                    f"{where}: {s.status.value} {s.reason}"
                )
            else:
                # inconsistent by less than the accuracy: "solved" must mean solved to that accuracy
                assert s.status is not Status.SOLVED or s.primal_residual <= backend.accuracy, where


# --------------------------------------------------------- failures are data
def inject(inst: qpbench.Instance, kind: str) -> qpbench.Instance:
    """``inst`` with a NaN, a crossed box, an indefinite P or mismatched shapes."""
    if kind == "nan_P":
        P = inst.P.copy()
        P[1, 2] = P[2, 1] = np.nan
        return replace(inst, P=P)
    if kind == "nan_b":
        return replace(inst, b=np.where(np.arange(len(inst.b)) == 3, np.nan, inst.b))
    if kind == "nan_lb":
        return replace(inst, lb=np.where(np.arange(len(inst.lb)) == 4, np.nan, inst.lb))
    if kind == "crossed_box":
        lb = inst.lb.copy()
        lb[2] = inst.ub[2] + 0.1
        return replace(inst, lb=lb)
    if kind == "nonconvex_P":
        P = inst.P.copy()
        P[0, 0] = -10.0
        return replace(inst, P=P)
    if kind == "mismatched_b":
        return replace(inst, b=inst.b[:-1])
    if kind == "mismatched_J":
        return replace(inst, J=inst.J[:, :-1])
    raise ValueError(kind)


#: Injected defect -> what the reason must say ("" where it is the solver's or numpy's own
#: exception).
EXPECTED_REASON = {
    "nan_P": "P has non-finite",
    "nan_b": "non-finite",
    "nan_lb": r"NaN at x\[4\]",
    "crossed_box": r"lb > ub at x\[2\]",
    "nonconvex_P": "non-convex",
    "mismatched_b": r"b has shape \(13,\)",
    "mismatched_J": "",
}
INJECTIONS = [
    (name, kind)
    for name in QP_BACKENDS
    for kind in ("nan_P", "nan_lb", "crossed_box", "nonconvex_P", "mismatched_b")
]
INJECTIONS += [("nullspace", kind) for kind in ("nan_b", "crossed_box", "mismatched_J")]


@pytest.mark.parametrize(("name", "kind"), INJECTIONS)
def test_bad_instances_fail_with_a_reason_and_the_run_goes_on(cases, name, kind):
    c = cases["projected"][0]
    backend = fresh(name, c)
    s = backend.step(inject(c.inst, kind), DT)
    assert s.status is Status.FAILED and s.qdot.shape == (7,) and not s.qdot.any()
    assert s.reason and re.search(EXPECTED_REASON[kind], s.reason), s.reason
    after = backend.step(c.inst, DT)  # the next tick is solved as if nothing happened
    assert after.ok, after.reason
    if backend.is_qp:
        assert np.abs(after.qdot - c.ref[:7]).max() <= backend.tolerance


@pytest.mark.parametrize("name", QP_BACKENDS)
def test_a_solver_exception_is_a_failed_step(cases, name, monkeypatch):
    c = cases["projected"][0]
    backend = fresh(name, c)

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded")

    if name in NATIVES:
        monkeypatch.setattr(backend, "_solve", boom)
    elif name == "daqp-compiled":
        monkeypatch.setattr(backend._tick, "solve", boom)
    else:
        monkeypatch.setattr(qpsolvers, "solve_problem", boom)
    s = backend.step(c.inst, DT)
    assert (
        s.status is Status.FAILED
        and not s.qdot.any()
        and "RuntimeError: solver exploded" in s.reason
    )
    monkeypatch.undo()
    assert backend.step(c.inst, DT).ok  # a persistent solver is rebuilt after the failure


# ------------------------------------------------- persistent solvers and warm starts
N_TICKS = 40


@lru_cache(maxsize=1)
def build_trajectories() -> dict[str, list[list[Case]]]:
    """Two closed-loop runs of N_TICKS ticks per formulation: one free, one against a joint limit.

    q is integrated with the reference qdot and put back on the trocar each tick,
    so consecutive instances differ as they do in a real run; ``vfi`` has a third run off
    the trocar, where its inequality binds (:func:`vfi_off_run`).
    """
    on, limit = (
        build_cases()["condensed"][0],
        next(c for c in build_cases()["condensed"] if c.label == "limit"),
    )
    runs: dict[str, list[list[Case]]] = {f: [] for f in SUITE}
    for start in (on, limit):
        q, t = start.inst.q_state, start.inst.t
        evaluators = {f: start.problem.with_formulation(f).evaluator for f in SUITE}
        run: dict[str, list[Case]] = {f: [] for f in SUITE}
        for _ in range(N_TICKS):
            for formulation, evaluator in evaluators.items():
                problem = suite_problem(start.problem, formulation, evaluator)
                inst = problem.instance(q, t)
                ref, active = reference(inst)
                run[formulation].append(Case(start.label, problem, inst, ref, active, 0.0))
            q = project_to_trocar(start.problem, q + DT * run["condensed"][-1].ref[:7])
            t += DT
        for formulation in SUITE:
            runs[formulation].append(run[formulation])
    runs["vfi"].append(vfi_off_run())
    return runs


def vfi_off_run() -> list[Case]:
    """``vfi`` from its first case off the trocar where its RCM inequality binds, q integrated
    with its own reference qdot (not put back on the trocar)."""
    binding = (c for c in build_cases()["vfi"] if c.label == "off" and c.ref is not None)
    start = next(c for c in binding if abs(vfi_row_residual(c)) < 1e-9)
    q, t, run = start.inst.q_state, start.inst.t, []
    for _ in range(N_TICKS):
        inst = start.problem.instance(q, t)
        ref, active = reference(inst)
        run.append(Case("off", start.problem, inst, ref, active, 0.0))
        q, t = q + DT * ref[:7], t + DT
    return run


@pytest.mark.parametrize("preset", ["default", "high"])
@pytest.mark.parametrize("formulation", SUITE)
@pytest.mark.parametrize("name", NATIVES)
def test_persistent_solvers_along_a_run(name, formulation, preset):
    """Created once, then updated in place each tick.

    Every tick within tolerance of the reference.
    """
    for run in build_trajectories()[formulation]:
        backend = fresh(name, run[0], preset=preset)
        steps = [backend.step(c.inst, DT) for c in run]
        assert [s.info["setup"] for s in steps] == [True] + [False] * (len(run) - 1)
        for k, (s, c) in enumerate(zip(steps, run)):
            assert s.ok, f"tick {k}: {s.reason}"
            error = np.abs(s.qdot - c.ref[:7]).max()
            assert error <= backend.tolerance and s.primal_residual <= backend.accuracy, (
                f"tick {k}: {error:.1e}"
            )
        if run[0].label == "limit" and formulation != "vfi":
            assert all(c.active for c in run)  # the limit binds during the whole run
        if run[0].label == "off":  # vfi's inequality binds during the whole run
            assert all(abs(vfi_row_residual(c)) < 1e-9 for c in run)


def test_clarabel_native_rebuild_mode():
    """With ``update_in_place=False`` Clarabel is rebuilt every tick, and gives the same answers."""
    run = build_trajectories()["projected"][1]
    backend = fresh("clarabel-native", run[0], preset="high", update_in_place=False)
    for c in run[:10]:
        s = backend.step(c.inst, DT)
        assert s.info["setup"] and s.status is Status.SOLVED
        assert np.abs(s.qdot - c.ref[:7]).max() <= SOLVED_FACTOR * backend.accuracy


@pytest.mark.parametrize("name", NATIVES)
def test_warm_start_and_reset(cases, name):
    """A second solve of the same instance starts from the first one's solution; reset drops it."""
    c = next(c for c in cases["paper"] if c.label == "limit")
    backend = fresh(name, c, preset="high")
    first, second = backend.step(c.inst, DT), backend.step(c.inst, DT)
    assert first.info["setup"] and not second.info["setup"]
    if (
        name == "clarabel-native"
    ):  # no warm start in Clarabel: the same iterations, data updated in place
        assert second.iterations == first.iterations and backend._in_place
    elif (
        name == "daqp-native"
    ):  # active set: one iteration confirms the previous, optimal, working set
        assert second.iterations == 1 < first.iterations
    else:
        assert second.iterations < first.iterations / 5
    backend.reset(c.problem, c.inst.q_state)
    assert backend.step(c.inst, DT).info["setup"]


def test_qpsolvers_warm_start_passes_the_previous_solution(cases, monkeypatch):
    c = cases["condensed"][0]
    seen = []
    solve = qpsolvers.solve_problem

    def spy(problem, solver, initvals=None, **kwargs):
        seen.append(None if initvals is None else initvals.copy())
        return solve(problem, solver, initvals=initvals, **kwargs)

    monkeypatch.setattr(qpsolvers, "solve_problem", spy)
    backend = fresh("osqp", c, warm_start=True)
    first = backend.step(c.inst, DT)
    backend.step(c.inst, DT)
    backend.reset(c.problem, c.inst.q_state)
    backend.step(c.inst, DT)
    assert seen[0] is None and np.array_equal(seen[1], first.x) and seen[2] is None


# ----------------------------------------------------------- null-space baseline
def log_mu(problem: qpbench.Problem, q: np.ndarray) -> float:
    """log of the manipulability (5) at q."""
    return float(np.log(problem.kinematics(q, problem.rcm)["mu"]))


def test_manipulability_gradient_is_the_derivative_of_log_mu_17(cases):
    """(J◇h) vec((J J^T)^-1) of (17)-(18) against central differences of log mu (5)."""
    h = 1e-6
    for c in cases["projected"][:10]:
        p, q = c.problem, c.inst.q_state
        grad = nullspace.grad_log_manipulability(c.inst.J, c.inst.JdH)
        numeric = np.array(
            [(log_mu(p, q + h * e) - log_mu(p, q - h * e)) / (2 * h) for e in np.eye(7)]
        )
        assert np.abs(grad - numeric).max() < 1e-7


def expected_nullspace(c: Case, gain: float) -> np.ndarray:
    """The task-priority answer computed independently.

    Minimum-norm solution of both tasks + projected gradient.
    """
    i = c.inst
    J_r, v_r = i.A[3 : 3 + i.n_rcm, :7], i.b[3 : 3 + i.n_rcm]
    stacked, target = np.vstack([i.J, J_r]), np.concatenate([i.v_d, v_r])
    Z = scipy.linalg.null_space(stacked, rcond=1e-10)
    grad = nullspace.grad_log_manipulability(i.J, i.JdH)
    return np.linalg.lstsq(stacked, target, rcond=1e-10)[0] + gain * Z @ Z.T @ grad


@pytest.mark.parametrize("formulation", qpbench.FORMULATIONS_OF_22)
def test_nullspace_meets_both_tasks_and_climbs_mu(cases, formulation):
    """Where both tasks are consistent: J_T qdot = v_d, J_r qdot = v_r.

    And the rest is the projected gradient.
    """
    checked = 0
    for c in cases[formulation]:
        if c.ref is None or c.label == "limit":
            continue
        backend = fresh("nullspace", c)
        s = backend.step(c.inst, DT)
        assert s.status is Status.SOLVED and s.info["clipped"] == 0
        J_r, v_r = c.inst.A[3 : 3 + c.inst.n_rcm, :7], c.inst.b[3 : 3 + c.inst.n_rcm]
        assert np.abs(c.inst.J @ s.qdot - c.inst.v_d).max() < 1e-9
        assert np.abs(J_r @ s.qdot - v_r).max() < 1e-9
        gain = c.problem.weights["h0"] / c.problem.weights["h1"]
        assert np.abs(s.qdot - expected_nullspace(c, gain)).max() < 1e-8
        checked += 1
    assert checked >= N_ON


def test_nullspace_keeps_the_tip_task_when_the_rcm_rows_are_inconsistent(cases):
    """paper off the trocar: the tip task exactly.

    The RCM rows in least squares within its null space.
    """
    for c in (c for c in cases["paper"] if c.label == "off"):
        s = fresh("nullspace", c).step(c.inst, DT)
        i = c.inst
        J_r, v_r = i.A[3:6, :7], i.b[3:6]
        assert np.abs(i.J @ s.qdot - i.v_d).max() < 1e-9
        Z = scipy.linalg.null_space(i.J)  # the best the RCM rows can do without disturbing the tip
        x0 = np.linalg.lstsq(i.J, i.v_d, rcond=None)[0]
        best = np.linalg.lstsq(J_r @ Z, v_r - J_r @ x0, rcond=None)[0]
        assert (
            np.linalg.norm(J_r @ s.qdot - v_r) <= np.linalg.norm(J_r @ (x0 + Z @ best) - v_r) + 1e-9
        )


def test_nullspace_clips_to_the_joint_box(cases):
    clipped = 0
    for c in (c for c in cases["projected"] if c.label in ("limit", "fast")):
        s = fresh("nullspace", c).step(c.inst, DT)
        lb, ub = c.inst.lb[:7], c.inst.ub[:7]
        assert np.all(s.qdot >= lb) and np.all(s.qdot <= ub)
        gain = c.problem.weights["h0"] / c.problem.weights["h1"]
        assert np.abs(s.qdot - np.clip(expected_nullspace(c, gain), lb, ub)).max() < 1e-8
        clipped += s.info["clipped"] > 0
    assert clipped >= N_LIMIT  # at least every limit case binds


def test_nullspace_gain_setting(cases):
    c = cases["condensed"][0]
    s = fresh("nullspace", c, manipulability_gain=0.0).step(c.inst, DT)
    assert np.abs(s.qdot - expected_nullspace(c, 0.0)).max() < 1e-8


def test_residuals_match_qpsolvers_solution(problems_by_formulation):
    """The per-tick residuals are qpsolvers' definitions, on random primal-dual points."""
    rng = np.random.default_rng(41)
    for formulation, problem in problems_by_formulation.items():
        inst = problem.instance(problem.q0 + 0.01, 0.2)
        for _ in range(5):
            x, y, z_box = (
                rng.normal(size=inst.n),
                rng.normal(size=inst.A.shape[0]),
                rng.normal(size=inst.n),
            )
            z_box[7:] = 0.0  # no dual on the free psi entries
            reference = qpsolvers.Solution(
                solution.qp_problem(inst), found=True, x=x, y=y, z=np.empty(0), z_box=z_box
            )
            expected = (
                reference.primal_residual(),
                reference.dual_residual(),
                reference.duality_gap(),
            )
            np.testing.assert_allclose(
                solution.residuals(inst, x, y, z_box), expected, rtol=1e-12, err_msg=formulation
            )


def test_daqp_native_reduces_the_rank_deficient_paper_equalities(problems_by_formulation):
    """On ``paper`` a warm-started DAQP update needs ``eq_reduction`` forced on (TUNED).

    ``paper`` has 15 equality rows, rank 14.
    """
    paper = problems_by_formulation["paper"]
    tuned = qpbench.run(paper, "daqp-native", plant="dynamic", duration=0.05).summary
    assert tuned["failures"] == 0 and tuned["tip_max_mm"] < 0.1
    automatic = qpbench.run(
        paper,
        qpbench.backend("daqp-native", options={"eq_reduction": 0}),
        plant="dynamic",
        duration=0.05,
    ).summary
    assert automatic["failures"] > 0 and "overdetermined" in automatic["first_failure"]


def test_fixed_patterns_gather_the_right_values(sinusoid):
    """CscPattern, RowStack and gather against dense numpy.

    They are the per-tick data of OSQP and Clarabel.
    """
    inst = sinusoid.instance(sinusoid.q0 + 0.03, 0.2)
    layout = inst.layout()
    upper = sparsity.CscPattern.upper(layout.P_mask())
    np.testing.assert_array_equal(upper.matrix(inst.P).toarray(), np.triu(inst.P))
    lower, high = sparsity.finite_bounds(inst)
    index, sign = np.concatenate([high, lower]), np.r_[np.ones(len(high)), -np.ones(len(lower))]
    rows = sparsity.RowStack(layout.A_mask(), index, sign)
    D = np.zeros((len(index), inst.n))
    D[np.arange(len(index)), index] = sign
    np.testing.assert_array_equal(rows.matrix(inst.A).toarray(), np.vstack([inst.A, D]))
    np.testing.assert_array_equal(
        rows.values(np.ascontiguousarray(inst.A)), rows.matrix(inst.A).data
    )
    z = np.random.default_rng(5).normal(size=len(index))
    np.testing.assert_allclose(rows.box_duals(z), D.T @ z, atol=1e-15)
    at = sparsity.gather(inst, [("b", None), ("ub", high), ("lb", lower)])
    np.testing.assert_array_equal(
        inst.qp_data().take(at), np.concatenate([inst.b, inst.ub[high], inst.lb[lower]])
    )
