"""The instance benchmark's test set: states along a closed loop and perturbed ones.

As (22) instances.

:func:`collect_states` takes seeded states (along a closed-loop run, off the
trocar, near a singularity, against the joint box); :func:`build_test_set`
makes each an instance per formulation with its diagnostics and a
high-accuracy reference solution (:func:`reference_solution`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Any, Iterable

import numpy as np
import qpsolvers

from qpbench.model.instance import Instance, SingularConfiguration
from qpbench.model.problem import Problem


@dataclass(frozen=True)
class State:
    """A state of the robot at which an instance is built.

    ``rcm`` is the trocar and ``target_shift`` moves the desired trajectory
    (both in m): perturbed states use them to leave the closed loop's path.
    """

    index: int
    tag: str  # "loop", "off_trocar", "near_singular", "bound_active"
    q: np.ndarray
    t: float
    rcm: np.ndarray
    target_shift: np.ndarray

    def apply(self, problem: Problem) -> Problem:
        """``problem`` with this state's trocar and shifted trajectory."""
        return replace(
            problem, rcm=self.rcm, trajectory=problem.trajectory.shifted(self.target_shift)
        )


@dataclass(frozen=True)
class TestInstance:
    """One instance of the test set, with its diagnostics and reference solution."""

    name: str
    state: State
    problem: Problem
    instance: Instance
    diagnostics: dict[str, Any]
    reference: np.ndarray | None  # high-accuracy x; None where (22) is infeasible

    def as_qpsolvers(self) -> qpsolvers.Problem:
        """The instance as a qpsolvers problem."""
        i = self.instance
        return qpsolvers.Problem(i.P, i.q, A=i.A, b=i.b, lb=i.lb, ub=i.ub)


def collect_states(
    problem: Problem, n: int, seed: int, backend: str = "proxsuite", duration: float | None = None
) -> list[State]:
    """``n`` states: 70% along a closed-loop run, 10% of each perturbed kind.

    - ``loop``: evenly spaced ticks of a dynamic-plant run of ``problem``
      (over ``duration`` s, default the scenario's);
    - ``off_trocar``: a loop state with the trocar moved 1-5 mm off the shaft;
    - ``near_singular``: the lowest-mu configurations of a seeded random pool,
      the trocar on their shaft and the target 2 mm from their tip;
    - ``bound_active``: a loop state whose target is moved 5-50 cm away, kept
      only where the reference solution has a bound active and exists.
    """
    from qpbench.sim.harness import run

    rng = np.random.default_rng(seed)
    n_loop = max(1, n - 3 * (n // 10))
    series = run(problem, backend, plant="dynamic", seed=seed, duration=duration).series
    ticks = np.linspace(0, len(series["t"]) - 1, n_loop).astype(int)
    zero = np.zeros(3)
    loop = [
        State(i, "loop", series["q"][k].copy(), float(series["t"][k]), problem.rcm, zero)
        for i, k in enumerate(ticks)
    ]
    extra = n - n_loop
    counts = {
        "off_trocar": extra - 2 * (extra // 3),
        "near_singular": extra // 3,
        "bound_active": extra // 3,
    }
    states = loop + _off_trocar(loop, counts["off_trocar"], rng)
    states += _near_singular(problem, counts["near_singular"], rng)
    states += _bound_active(problem, loop, counts["bound_active"], rng)
    return [replace(s, index=i) for i, s in enumerate(states)]


def _off_trocar(loop: list[State], count: int, rng: np.random.Generator) -> list[State]:
    picked = [loop[int(k)] for k in rng.integers(len(loop), size=count)]
    shifts = rng.normal(size=(count, 3))
    shifts *= (rng.uniform(1e-3, 5e-3, size=count) / np.linalg.norm(shifts, axis=1))[:, None]
    return [replace(s, tag="off_trocar", rcm=s.rcm + d) for s, d in zip(picked, shifts)]


def _near_singular(problem: Problem, count: int, rng: np.random.Generator) -> list[State]:
    pool = rng.uniform(
        0.9 * problem.q_min, 0.9 * problem.q_max, size=(40 * max(count, 1), problem.nq)
    )
    kin = [problem.kinematics(q, problem.rcm) for q in pool]
    order = np.argsort([k["mu"] for k in kin])
    states = []
    for i in order[:count]:
        k, (X_d, _) = kin[i], problem.target(0.0)
        axis = (k["tip"] - k["wrist"]) / problem.kinematics.d
        states.append(
            State(0, "near_singular", pool[i], 0.0, k["tip"] - 0.12 * axis, k["tip"] + 2e-3 - X_d)
        )
    return states


def _bound_active(
    problem: Problem, loop: list[State], count: int, rng: np.random.Generator
) -> list[State]:
    """Loop states with the target moved just inside the edge of feasibility, where the box binds.

    With hard tip and RCM equalities, (22) goes from "no bound active" to
    infeasible over a narrow range of target distances; a bisection on the
    distance finds the edge, and the state just inside it is kept when its
    reference solution has an active bound.
    """
    condensed = problem.with_formulation("condensed")
    states: list[State] = []
    for _ in range(5 * max(count, 1)):
        if len(states) == count:
            break
        base = loop[int(rng.integers(len(loop)))]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)

        def solve(
            distance: float, base: State = base, direction: np.ndarray = direction
        ) -> tuple[State, Instance, np.ndarray | None]:
            state = replace(base, tag="bound_active", target_shift=distance * direction)
            inst = state.apply(condensed).instance(state.q, state.t)
            return state, inst, reference_solution(inst)

        feasible, infeasible = 0.0, 1.0
        for _ in range(30):
            middle = 0.5 * (feasible + infeasible)
            feasible, infeasible = (
                (middle, infeasible) if solve(middle)[2] is not None else (feasible, middle)
            )
        state, inst, x = solve(feasible)
        if x is not None and min(np.min(x - inst.lb), np.min(inst.ub - x)) < 1e-7:
            states.append(state)
    return states


def reference_solution(inst: Instance) -> np.ndarray | None:
    """High-accuracy x by Clarabel (1e-10), checked; None if (22) is infeasible there."""
    problem = qpsolvers.Problem(inst.P, inst.q, A=inst.A, b=inst.b, lb=inst.lb, ub=inst.ub)
    with warnings.catch_warnings():  # infeasible instances are expected here
        warnings.simplefilter("ignore")
        solution = qpsolvers.solve_problem(
            problem, solver="clarabel", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10
        )
    if not solution.found or solution.primal_residual() > 1e-7:
        return None
    return solution.x


def build_test_set(
    problem: Problem, states: list[State], formulations: Iterable[str]
) -> list[TestInstance]:
    """Every state as an instance of each formulation, with diagnostics and reference."""
    test_set = []
    for formulation in formulations:
        variant = problem.with_formulation(formulation)
        for state in states:
            at_state = state.apply(variant)
            try:
                inst = at_state.instance(state.q, state.t)
            except SingularConfiguration:
                continue
            name = f"{problem.name}_{formulation}_{state.index:04d}_{state.tag}"
            test_set.append(
                TestInstance(
                    name, state, at_state, inst, inst.diagnostics(), reference_solution(inst)
                )
            )
    return test_set
