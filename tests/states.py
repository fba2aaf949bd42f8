"""States on the trocar along a scenario, for the tolerance tests and the latency benchmark.

- :func:`project_to_trocar`: joint angles near q with E_rcm(q) = 0 (2);
- :func:`trocar_rollout`: a kinematic run of the scenario, kept on the trocar;
- :func:`trocar_states`: seeded samples of that run, perturbed and projected back.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from qpbench.model.initial import solve_onto

if TYPE_CHECKING:
    from qpbench.model.problem import Problem


def project_to_trocar(
    problem: "Problem", q: np.ndarray, tol: float = 1e-13, max_iter: int = 30
) -> np.ndarray:
    """Joint angles near ``q`` with E_rcm(q) = 0 (2), tip free.

    By :func:`qpbench.model.initial.solve_onto`.

    Raises ``RuntimeError`` if ``|E_rcm|`` does not fall below ``tol`` (m).
    """
    projected = solve_onto(problem.kinematics, q, problem.rcm, None, tol, max_iter)
    if projected is None:
        raise RuntimeError(
            f"could not bring q = {q} onto the trocar in {max_iter} Gauss-Newton steps"
        )
    return projected


def trocar_rollout(problem: "Problem", ticks: int, period: float) -> list[tuple[np.ndarray, float]]:
    """States ``(q, t)`` of a kinematic run of the scenario from q0, ``period`` seconds apart.

    qdot is the solution of the KKT system (25) of the ``condensed`` form
    (clipped to the box); after each step q is brought back on the trocar,
    so that every state has |E_rcm| < 1e-13 m.
    """
    condensed = problem.with_formulation("condensed")
    q, states = problem.q0.copy(), []
    for k in range(ticks):
        t = k * period
        states.append((q, t))
        inst = condensed.instance(q, t)
        qdot = np.clip(np.linalg.solve(inst.W, inst.l)[: len(q)], inst.lb, inst.ub)
        q = project_to_trocar(problem, q + period * qdot)
    return states


def trocar_states(
    problem: "Problem", count: int, seed: int, spread: float = 0.03, period: float = 0.05
) -> list[tuple[np.ndarray, float]]:
    """``count`` seeded states ``(q, t)`` on the trocar along the scenario.

    Each is a state of :func:`trocar_rollout` (the whole scenario at
    ``period``) picked at random, perturbed by a normal of ``spread`` rad
    and brought back on the trocar (|E_rcm| < 1e-13 m).
    """
    rollout = trocar_rollout(problem, int(round(problem.duration / period)), period)
    rng = np.random.default_rng(seed)
    states = []
    for k in rng.integers(len(rollout), size=count):
        q, t = rollout[k]
        q = np.clip(q + spread * rng.standard_normal(len(q)), problem.q_min, problem.q_max)
        states.append((project_to_trocar(problem, q), t))
    return states
