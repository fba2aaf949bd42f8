"""Loading a scenario file into a :class:`~qpbench.model.problem.Problem`.

:func:`load_nominal` reads and validates the file (:mod:`qpbench.model.scenario`),
reads the robot (Pinocchio for the limits, :mod:`qpbench.model.kinematics`
for the CasADi graph), checks what needs the robot (joint counts, frames, the
trocar between wrist and tip, q0 inside the limits, the tip path against the
joint limits) and builds the problem; :func:`load_problem` also draws the
initial state of a seed (:mod:`qpbench.model.initial`).  Every error names the
file and the key (:class:`~qpbench.model.scenario.ScenarioError`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from qpbench.common.quiet import native_stderr_silenced
from qpbench.model import effects, initial
from qpbench.model.catalog import list_problems
from qpbench.model.kinematics import Kinematics, build_kinematics
from qpbench.model.paths import problems_dir
from qpbench.model.problem import Problem, check_formulation, qp_evaluator
from qpbench.model.qp import N_TASK
from qpbench.model.robots import Robot, resolve_robot
from qpbench.model.scenario import ScenarioError, read_scenario
from qpbench.model.trajectories import Context, LimitCheck, make_trajectory


def resolve_problem_path(name_or_path: str | Path) -> Path:
    """A scenario name in ``problems/`` (``sinusoid``) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return path
    candidate = problems_dir() / f"{name_or_path}.toml"
    if not candidate.exists():
        raise ScenarioError(
            f"unknown problem {str(name_or_path)!r}; available: {', '.join(list_problems())}"
        )
    return candidate


def load_problem(
    name_or_path: str | Path, formulation: str | None = None, seed: int | None = None
) -> Problem:
    """Load a scenario and build its problem (22), from the initial state of ``seed``.

    Parameters
    ----------
    name_or_path
        A name from ``problems/`` (``"sinusoid"``) or a path to a TOML file.
    formulation
        ``"paper"``, ``"projected"`` or ``"condensed"``; overrides the scenario's.
    seed
        Seed of the random initial state, used only when the scenario's
        ``[initial]`` section draws one (:mod:`qpbench.model.initial`).
    """
    return initial.apply(load_nominal(name_or_path, formulation), seed)


def load_nominal(name_or_path: str | Path, formulation: str | None = None) -> Problem:
    """The scenario as written: its q0, trocar and trajectory, before the ``[initial]`` section.

    :func:`qpbench.model.initial.apply` makes a run's problem of it; loading it once
    and applying it per seed is what :func:`load_problem` does in one go.
    """
    path = resolve_problem_path(name_or_path)
    s = read_scenario(path)
    top = s[""]
    formulation = formulation or top["formulation"]
    check_formulation(formulation)
    robot = resolve_robot(top["robot"], path.parent, f"{path}: robot")
    model, kin = _robot_model(robot, s["frames"], path)
    nq = model.nq
    q_min, q_max, qd_max = (
        model.lowerPositionLimit.copy(),
        model.upperPositionLimit.copy(),
        model.velocityLimit.copy(),
    )
    weights = dict(s["weights"])
    if weights["alpha"] * top["dt"] > 1.0:
        raise ScenarioError(
            f"{path}: [weights] alpha: alpha * dt must be <= 1 (got "
            f"{weights['alpha'] * top['dt']:g})"
        )
    q_nominal = np.array(_per_joint(top["q0"], nq, robot, f"{path}: q0"))
    qdd_max = _acceleration_limits(s["limits"], robot, nq, path)
    _check_inside(q_nominal, q_min, q_max, f"{path}: q0")
    _controller_gains(s["controller"], robot, nq, path)
    effects.check(s, nq, {frame.name for frame in model.frames}, str(path))
    rcm = _trocar(s["trocar"], kin, q_nominal, path)
    start = kin(q_nominal, rcm)["tip"]
    check = tip_motion_check(
        kin, q_nominal, rcm, qd_max, qdd_max if np.isfinite(qdd_max).all() else None
    )
    trajectory = make_trajectory(s["trajectory"], Context(start, path, check))
    return Problem(
        name=top.get("name", path.stem),
        source=path,
        robot=robot,
        formulation=formulation,
        kinematics=kin,
        q0=q_nominal,
        q_min=q_min,
        q_max=q_max,
        qd_max=qd_max,
        rcm=rcm,
        trajectory=trajectory,
        weights=weights,
        dt=top["dt"],
        duration=top["duration"],
        qdd_max=qdd_max,
        acceleration_bounds=s["limits"].get("acceleration_bounds"),
        file_sections=s,
        evaluator=qp_evaluator(kin, formulation, trajectory),
    )


def _robot_model(robot: Robot, frames: dict[str, str], path: Path) -> tuple[pin.Model, Kinematics]:
    """Pinocchio's model of the robot's URDF and the CasADi kinematics.

    With the scenario's frame names.
    """
    try:
        with native_stderr_silenced():  # urdfdom prints its parse errors: the message says it
            model = pin.buildModelFromUrdf(str(robot.urdf))
    except (RuntimeError, ValueError) as exc:
        raise ScenarioError(
            f"{path}: robot: Pinocchio cannot read {robot.urdf} ({str(exc).splitlines()[0]})"
        ) from None
    names = {**robot.frames, **frames}
    missing = [key for key, name in names.items() if not model.existFrame(name)]
    if missing:
        where = "[frames]" if any(k in frames for k in missing) else f"robot {robot.name!r}"
        raise ScenarioError(
            f"{path}: {where} {missing[0]}: {robot.urdf.name} has no frame {names[missing[0]]!r}"
        )
    try:
        kin = build_kinematics(
            robot.urdf, wrist=names["wrist"], tip=names["tip"], flange=names["flange"]
        )
    except ValueError as exc:
        raise ScenarioError(f"{path}: robot: {exc}") from None
    return model, kin


def _per_joint(values: list[float], nq: int, robot: Robot, where: str) -> list[float]:
    """``values`` if it has one entry per joint, else an error naming ``where``."""
    if len(values) != nq:
        raise ScenarioError(
            f"{where}: expected a list of {nq} numbers (one per joint of {robot.name}), got "
            f"{values!r}"
        )
    return values


def _acceleration_limits(limits: dict[str, Any], robot: Robot, nq: int, path: Path) -> np.ndarray:
    """Joint acceleration limits (rad/s^2).

    ``[limits] acceleration``, else the robot data's, else infinite.

    Bounds switched on (``acceleration_bounds = true``, or formulation ``soft``)
    with no limit known is an error naming the key.
    """
    if "acceleration" in limits:
        values = np.array(
            _per_joint(limits["acceleration"], nq, robot, f"{path}: [limits] acceleration")
        )
        if (values <= 0).any():
            raise ScenarioError(
                f"{path}: [limits] acceleration: every limit must be positive, got "
                f"{values.tolist()}"
            )
        return values
    if robot.acceleration is not None:
        return np.asarray(robot.acceleration, dtype=float)
    if limits.get("acceleration_bounds"):
        raise ScenarioError(
            f"{path}: [limits] acceleration_bounds: robot {robot.name!r} has no acceleration "
            "limits; give [limits] acceleration"
        )
    return np.full(nq, np.inf)


def _controller_gains(controller: dict[str, Any], robot: Robot, nq: int, path: Path) -> None:
    """Fill ``[controller] kp, kd`` from the robot data where the scenario gives none.

    Check their lengths.
    """
    for key in ("kp", "kd"):
        if key not in controller and key in robot.controller:
            controller[key] = robot.controller[key]
        if key in controller:
            _per_joint(controller[key], nq, robot, f"{path}: [controller] {key}")


def tip_motion_check(
    kin: Kinematics,
    q: np.ndarray,
    r_rcm: np.ndarray,
    qd_max: np.ndarray,
    qdd_max: np.ndarray | None,
) -> LimitCheck:
    """A load-time check of a tip path against the joint limits.

    Linearized at the start configuration ``q``.

    The joint velocities (accelerations) a tip velocity v (acceleration a)
    needs while the shaft stays in the trocar are at least the minimum-norm
    solution of ``[J_T; N^T J_rcm] qdot = [v; 0]`` (4): the check refuses a
    path where that solution exceeds ``qd_max`` (``qdd_max``, where the robot
    publishes one) at some sample.  Only a necessary condition (the
    Jacobians change along the path), which catches a mistyped time column.
    """
    k = kin(q, r_rcm)
    rows = np.vstack([k["J_T"], k["N"].T @ k["J_rcm"]])
    tip_to_joints = np.linalg.pinv(rows)[:, :N_TASK]

    def check(
        times: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, where: str
    ) -> None:
        for what, tip, limit, unit in (
            ("speed", velocity, qd_max, "rad/s"),
            ("acceleration", acceleration, qdd_max, "rad/s^2"),
        ):
            if limit is None:
                continue
            joints = tip @ tip_to_joints.T
            ratio = np.abs(joints) / limit
            k_bad, j_bad = np.unravel_index(np.argmax(ratio), ratio.shape)
            if ratio[k_bad, j_bad] > 1.0:
                raise ScenarioError(
                    f"{where}: the tip {what} {np.linalg.norm(tip[k_bad]):.3g} at t = "
                    f"{times[k_bad]:.3f} s needs joint {j_bad + 1} at {joints[k_bad, j_bad]:.3g} "
                    f"{unit}, beyond its limit {limit[j_bad]:.3g} (checked at q0; set [trajectory] "
                    "check_limits = false to run it anyway)"
                )

    return check


def _check_inside(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, where: str) -> None:
    outside = np.flatnonzero((q < q_min) | (q > q_max))
    if outside.size:
        i = int(outside[0])
        raise ScenarioError(
            f"{where}: joint {i + 1} at {q[i]:.4f} rad is outside its limits [{q_min[i]:.4f}, "
            f"{q_max[i]:.4f}]"
        )


def _trocar(spec: dict[str, Any], kin: Kinematics, q0: np.ndarray, path: Path) -> np.ndarray:
    """Trocar point r_rcm.

    Given, or ``insertion`` metres back from the tip along the shaft at q0.
    """
    k = kin(q0, np.zeros(3))
    axis = (k["tip"] - k["wrist"]) / kin.d
    if "insertion" in spec:
        if spec["insertion"] >= kin.d:
            raise ScenarioError(
                f"{path}: [trocar] insertion: must be shorter than the shaft ({kin.d:.3f} m)"
            )
        return k["tip"] - spec["insertion"] * axis
    point = np.array(spec["point"])
    along = float((point - k["wrist"]) @ axis)
    off_axis = float(np.linalg.norm(np.cross(point - k["wrist"], axis)))
    if not 0.0 < along < kin.d or off_axis > 0.01:
        raise ScenarioError(
            f"{path}: [trocar] point: not between the wrist and the tool tip at q0 "
            f"({along:.3f} m along the shaft, {1e3 * off_axis:.1f} mm off it)"
        )
    return point
