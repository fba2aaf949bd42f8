"""Seeded initial states of a run: the ``[initial]`` section of a scenario.

:func:`apply` turns the *nominal* problem of a scenario (its ``q0``, its
trocar, its trajectory through the tip at ``q0``) into the problem a run
starts from, drawing what the section asks for from the run's seed.  The
distributions (``docs/scenarios.md``, *Initial states*):

(a) ``random_pose``: the shaft through the trocar, another elbow pose and
    another insertion depth.  A joint displacement ``delta`` is drawn
    uniformly in ``+-self_motion_spread`` rad per joint and a depth ``l``
    uniformly in ``[insertion_min, insertion_max]`` (m; the depth at q0 if
    neither is given).  From q0 the arm follows, in :data:`PATH_STEPS` steps,
    the self-motion of the tip and trocar tasks (each step is the projection
    of ``delta / PATH_STEPS`` on the null space of ``[J_T; J_rcm]``, (4))
    while the tip slides along the shaft line to depth ``l``; after every step
    a Gauss-Newton solve puts the tip back on its target and the shaft through
    the trocar (E_rcm = 0, (2)).  A draw whose end lies closer than
    ``limit_margin`` rad to a joint limit, or whose solve fails, is drawn
    again (up to :data:`MAX_DRAWS` times): the distribution is the one above
    conditioned on the margin.
(b) ``random_tip_offset``, ``random_rcm_offset``: the desired trajectory
    moved by exactly that many metres in a uniformly random direction, the
    trocar moved by that many metres in a uniformly random direction normal
    to the shaft at the initial configuration (so that |E_rcm(0)| is the
    offset when the shaft starts through the trocar).  They add to the fixed
    ``tip_offset`` and ``rcm_offset``.
(c) ``random_q0``: q0 plus a uniform perturbation of ``+-random_q0_spread``
    rad per joint, clipped to 1e-3 rad inside the limits (the original
    random start, unchanged).

Seeding: (c) draws from ``numpy.random.default_rng(seed)`` as it always
did; (a), the tip offset and the trocar offset each draw from their own
stream ``default_rng([seed, k])`` (k = 1, 2, 3), so that enabling one never
changes what another draws.  The seed alone fixes the start: ``qpbench run
PROBLEM --seed S`` starts where seed S of a sweep does.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from qpbench.model.kinematics import Kinematics
from qpbench.model.sections import InitialSection
from qpbench.model.scenario import ScenarioError

if TYPE_CHECKING:
    from qpbench.model.problem import Problem

#: Steps of the self-motion path of ``random_pose``, each followed by a Gauss-Newton solve.
PATH_STEPS = 20
#: Draws of ``random_pose`` tried before giving up on a seed.
MAX_DRAWS = 100
#: Margin (rad) inside the limits to which ``random_q0`` clips.
RANDOM_Q0_MARGIN = 1e-3
#: Stream index of each seeded draw besides ``random_q0``'s (``default_rng([seed, k])``).
STREAMS = {"pose": 1, "tip": 2, "rcm": 3}
#: Keys of :func:`start_offsets`, in table order.
START_KEYS = (
    "start_tip_mm",
    "start_rcm_mm",
    "start_insertion_mm",
    "start_dq_rad",
    "start_margin_rad",
    "start_mu",
)


def apply(nominal: Problem, seed: int | None) -> Problem:
    """The problem a run with ``seed`` starts from.

    ``nominal`` with its ``[initial]`` section drawn.

    Parameters
    ----------
    nominal
        The scenario as written (:func:`qpbench.model.loading.load_nominal`): q0,
        trocar and trajectory without any offset.
    seed
        Seed of the random draws (0 if None); ignored if the section draws nothing.

    Raises
    ------
    ScenarioError
        Inconsistent keys, or no ``random_pose`` draw inside the limits.
    """
    spec, where = nominal.sections.initial, f"{nominal.source}: [initial]"
    seed = 0 if seed is None else int(seed)
    _check(spec, nominal.kinematics, where)
    q0 = nominal.q0
    if spec.random_q0:
        q0 = joint_perturbation(
            q0, nominal.q_min, nominal.q_max, spec.random_q0_spread, np.random.default_rng(seed)
        )
    if spec.random_pose:
        q0 = trocar_pose(nominal, spec, _stream(seed, "pose"), f"{where} random_pose (seed {seed})")
    tip_shift = spec.random_tip_offset * _unit(_stream(seed, "tip").standard_normal(3))
    k = nominal.kinematics(q0, nominal.rcm)
    axis = (k["tip"] - k["wrist"]) / nominal.kinematics.d
    rcm_shift = spec.random_rcm_offset * _unit(
        _normal_to(axis, _stream(seed, "rcm").standard_normal(3))
    )
    trajectory = nominal.trajectory.shifted(np.array(spec.tip_offset)).shifted(tip_shift)
    return replace(
        nominal,
        q0=q0,
        rcm=nominal.rcm + np.array(spec.rcm_offset) + rcm_shift,
        trajectory=trajectory,
        seed=seed,
    )


def joint_perturbation(
    q0: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, spread: float, rng: np.random.Generator
) -> np.ndarray:
    """(c): ``q0 + U(-spread, spread)`` per joint, clipped inside the limits.

    Clipped to :data:`RANDOM_Q0_MARGIN` inside them.
    """
    q = q0 + rng.uniform(-spread, spread, size=q0.shape)
    return np.clip(q, q_min + RANDOM_Q0_MARGIN, q_max - RANDOM_Q0_MARGIN)


def trocar_pose(
    nominal: Problem, spec: InitialSection, rng: np.random.Generator, where: str
) -> np.ndarray:
    """(a): a configuration with the shaft through the trocar.

    Another elbow pose and depth (module docstring).
    """
    kin, rcm, q = nominal.kinematics, nominal.rcm, nominal.q0
    along = kin(q, rcm)["tip"] - rcm
    depth0 = float(np.linalg.norm(along))
    axis = along / depth0
    low = depth0 if spec.insertion_min is None else spec.insertion_min
    high = depth0 if spec.insertion_max is None else spec.insertion_max
    margin, spread = spec.limit_margin, spec.self_motion_spread
    for _ in range(MAX_DRAWS):
        delta = rng.uniform(-spread, spread, size=q.shape)
        depth = rng.uniform(low, high)
        end = self_motion(
            kin,
            q,
            rcm,
            delta,
            [rcm + d * axis for d in np.linspace(depth0, depth, PATH_STEPS + 1)[1:]],
        )
        if (
            end is not None
            and np.all(end >= nominal.q_min + margin)
            and np.all(end <= nominal.q_max - margin)
        ):
            return end
    raise ScenarioError(
        f"{where}: no configuration {margin:g} rad inside the joint limits in {MAX_DRAWS} draws; "
        "lower self_motion_spread or limit_margin"
    )


def self_motion(
    kin: Kinematics, q: np.ndarray, rcm: np.ndarray, delta: np.ndarray, tips: list[np.ndarray]
) -> np.ndarray | None:
    """Follow the null space of ``[J_T; J_rcm]`` by ``delta`` while the tip goes through ``tips``.

    Step k adds the projection of ``delta / len(tips)`` on the null space at
    the current q, then :func:`solve_onto` ``tips[k]`` with the shaft through
    ``rcm``.  None if a solve fails.
    """
    for tip in tips:
        k = kin(q, rcm)
        null = null_space(np.vstack([k["J_T"], k["J_rcm"]]))
        moved = solve_onto(kin, q + null @ (null.T @ delta) / len(tips), rcm, tip)
        if moved is None:
            return None
        q = moved
    return q


def null_space(J: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """Orthonormal basis (columns) of the null space of ``J``, from its SVD."""
    _, s, Vt = np.linalg.svd(J)
    rank = int(np.sum(s > rcond * s[0]))
    return Vt[rank:].T


def solve_onto(
    kin: Kinematics,
    q: np.ndarray,
    rcm: np.ndarray,
    tip: np.ndarray | None,
    tol: float = 1e-12,
    max_iter: int = 50,
) -> np.ndarray | None:
    """Joint angles near ``q`` with the tip at ``tip`` and E_rcm = 0 (2).

    Gauss-Newton, minimum-norm steps.

    The residual is ``[tip(q) - tip; E_rcm(q)]`` with Jacobian ``[J_T; J_rcm]``
    (4), rank 5 (``docs/problem.md``); with ``tip=None`` only ``E_rcm(q)``
    with ``J_rcm`` (the shaft onto the trocar, the tip free).  None if its
    norm (m) does not fall below ``tol`` in ``max_iter`` steps.
    """
    for _ in range(max_iter):
        k = kin(q, rcm)
        if tip is None:
            residual, jacobian = k["E_rcm"], k["J_rcm"]
        else:
            residual = np.concatenate([k["tip"] - tip, k["E_rcm"]])
            jacobian = np.vstack([k["J_T"], k["J_rcm"]])
        if np.linalg.norm(residual) < tol:
            return q
        q = q - np.linalg.lstsq(jacobian, residual, rcond=1e-10)[0]
    return None


def start_offsets(problem: Problem) -> dict[str, float]:
    """How far a run of ``problem`` starts from its task, at t = 0 and q0 (:data:`START_KEYS`).

    ``start_tip_mm`` = |tip - X_d(0)|, ``start_rcm_mm`` = |E_rcm| (2),
    ``start_insertion_mm`` = distance from the trocar to the tip along the
    shaft, ``start_dq_rad`` = |q0 - (the scenario's q0)| (2-norm),
    ``start_margin_rad`` = the smallest distance of a joint to its limits,
    ``start_mu`` = the manipulability (5).
    """
    k = problem.kinematics(problem.q0, problem.rcm)
    axis = (k["tip"] - k["wrist"]) / problem.kinematics.d
    margin = np.minimum(problem.q0 - problem.q_min, problem.q_max - problem.q0)
    return {
        "start_tip_mm": 1e3 * float(np.linalg.norm(k["tip"] - problem.target(0.0)[0])),
        "start_rcm_mm": 1e3 * float(np.linalg.norm(k["E_rcm"])),
        "start_insertion_mm": 1e3 * float((k["tip"] - problem.rcm) @ axis),
        "start_dq_rad": float(np.linalg.norm(problem.q0 - np.array(problem.sections.q0))),
        "start_margin_rad": float(margin.min()),
        "start_mu": float(k["mu"]),
    }


def _check(spec: InitialSection, kin: Kinematics, where: str) -> None:
    """Consistency of the keys of ``[initial]`` (each alone is checked by the schema)."""
    if spec.random_pose and spec.random_q0:
        raise ScenarioError(
            f"{where} random_pose: cannot be combined with random_q0 (choose one start)"
        )
    given = [key for key in ("insertion_min", "insertion_max") if spec.given(key)]
    if given and not spec.random_pose:
        raise ScenarioError(f"{where} {given[0]}: only used with random_pose = true")
    if len(given) == 1:
        raise ScenarioError(f"{where} {given[0]}: give both insertion_min and insertion_max")
    low, high = spec.insertion_min, spec.insertion_max  # both given, or neither, from here
    if low is not None and high is not None and low > high:
        raise ScenarioError(f"{where} insertion_min: larger than insertion_max")
    if high is not None and high >= kin.d:
        raise ScenarioError(
            f"{where} insertion_max: must be shorter than the shaft ({kin.d:.3f} m)"
        )


def _stream(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, STREAMS[name]])


def _normal_to(axis: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` without its component along the unit ``axis``."""
    return v - (v @ axis) * axis


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
