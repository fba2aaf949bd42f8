"""Problem (22) of Hu et al. for a scenario: the QP, the KKT system (25), diagnostics.

``load_problem`` reads a scenario file, builds the CasADi kinematics once and
returns a :class:`Problem`; ``Problem.instance(q, t)`` evaluates the
kinematics with one compiled-function call and assembles, for one control
tick, the QP in qpsolvers' convention::

    minimize 1/2 x^T P x + q^T x   s.t.   A x = b,   lb <= x <= ub

Formulations (``docs/problem.md``):

``paper``
    (22) as written: x = [qdot (7); psi (9)], RCM rows J_rcm qdot = v_rcm (3).
``projected``
    the RCM rows (constraint and h3 penalty) projected on the plane normal to
    the shaft: N^T J_rcm qdot = N^T v_rcm (2 rows), so [J_T; N^T J_rcm] has
    full row rank 5 and the equalities stay consistent off the trocar.
``condensed``
    ``projected`` with psi = vec((J_T J_T^T)^-1) eliminated: x = qdot, and the
    manipulability term becomes the linear term -h0 (grad log mu)^T qdot.
``soft``
    ``condensed`` with a slack on the tip rows (x = [qdot; s], weight
    ``w_tip``), by default joint acceleration bounds in the box, and the RCM
    rows' target limited to the RCM rates the box reaches
    (:func:`qpbench.model.qp.reachable_rcm_target`): feasible at every state, so
    the robot never holds because the tip or the trocar is out of reach.

Every formulation can have the acceleration bounds
``|qdot - qdot_prev| <= qdd_max dt`` (``[limits] acceleration_bounds``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from qpbench.model import effects
from qpbench.model import initial
from qpbench.model.codegen import FlatEvaluator, compile_function, span_view
from qpbench.model.kinematics import Kinematics, build_kinematics
from qpbench.model.paths import problems_dir
from qpbench.model.qp import N_TASK, build_qp_function, merged_box, param_layout
from qpbench.model.robots import Robot, resolve_robot
from qpbench.model.scenario import (ACCELERATION_BOUNDED, CONDENSED_FORMS, DEFAULT_TIP_WEIGHT, FORMULATIONS, ScenarioError,
                              read_scenario)
from qpbench.model.trajectories import Context, LimitCheck, Trajectory, make_trajectory

#: Array fields of :class:`Instance` that are outputs of the compiled QP function, by output name.
ARRAY_OUTPUTS = {
    "P": "P", "q": "q", "A": "A", "b": "b", "lb": "lb", "ub": "ub", "J": "J_T", "J_rcm": "J_rcm", "JdH": "JdH",
    "N": "N", "tip": "tip", "wrist": "wrist", "rcm_error": "E_rcm", "v_d": "v_d", "v_rcm": "v_rcm", "X_d": "X_d",
}
#: The QP's arrays, in the order of :meth:`Instance.qp_data`.
QP_FIELDS = ("P", "q", "A", "b", "lb", "ub")
#: An instance is certified convex when the smallest LDL^T pivot of P exceeds this fraction of its scale.
CONVEXITY_MARGIN = 1e-9
#: Below this manipulability (5) J_T J_T^T counts as singular: the ``condensed`` form is undefined.
SINGULAR_MU = 1e-6


class Layout(NamedTuple):
    """What the structure of a persistent solver depends on (:meth:`Instance.layout`).

    Sizes, which bounds are finite, and which entries of P and A may be
    nonzero (boolean masks stored as bytes, so that layouts compare cheaply).
    """

    n: int
    m: int
    lb_finite: bytes
    ub_finite: bytes
    P_structure: bytes
    A_structure: bytes

    @classmethod
    def of(cls, lb: np.ndarray, ub: np.ndarray, P_mask: np.ndarray, A_mask: np.ndarray) -> "Layout":
        """The layout of a QP with bounds ``lb, ub`` and nonzero masks of P and A."""
        as_bytes = (np.isfinite(lb), np.isfinite(ub), np.asarray(P_mask, bool), np.asarray(A_mask, bool))
        return cls(len(lb), len(A_mask), *(np.ascontiguousarray(a).tobytes() for a in as_bytes))

    def P_mask(self) -> np.ndarray:
        """Entries of P that may be nonzero (n x n)."""
        return np.frombuffer(self.P_structure, dtype=bool).reshape(self.n, self.n)

    def A_mask(self) -> np.ndarray:
        """Entries of A that may be nonzero (m x n)."""
        return np.frombuffer(self.A_structure, dtype=bool).reshape(self.m, self.n)


def qp_data_layout(n: int, m: int) -> dict[str, tuple[int, int]]:
    """``name -> (start, size)`` of each array in :meth:`Instance.qp_data` (n variables, m equalities)."""
    sizes = dict(zip(QP_FIELDS, (n * n, n, m * n, m, n, n)))
    starts = np.cumsum([0, *sizes.values()])[:-1].tolist()
    return {name: (start, size) for (name, size), start in zip(sizes.items(), starts)}


class SingularConfiguration(ValueError):
    """J_T J_T^T is singular at the requested state (mu = 0)."""


@dataclass(eq=False)
class Instance:
    """Problem (22) at one state, in qpsolvers' convention, with (25) and diagnostics.

    Built once per control tick by :meth:`Problem.instance`; backends read
    it and must not modify it (it is not frozen only to keep its
    construction cheap).

    An instance made by :meth:`Problem.instance` holds the compiled
    function's output buffer and creates each array field (a view into it)
    on first access; ``dataclasses.replace`` works as on any dataclass and
    gives an ordinary instance.

    ``x = [qdot; psi]`` for ``paper`` and ``projected``, ``x = qdot`` for
    ``condensed`` and ``x = [qdot; s]`` (the tip slack) for ``soft``;
    ``qdot_prev`` is the previous command the box's acceleration bounds start from.  ``J`` and ``J_rcm`` are the full 3 x nq Jacobians of (4);
    the RCM rows actually used are ``A[3:3 + n_rcm, :nq]``.
    """

    formulation: str
    t: float
    q_state: np.ndarray
    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    J: np.ndarray
    J_rcm: np.ndarray
    JdH: np.ndarray
    N: np.ndarray
    mu: float
    tip: np.ndarray
    wrist: np.ndarray
    rcm_error: np.ndarray
    X_d: np.ndarray
    v_d: np.ndarray
    v_rcm: np.ndarray
    qdot_prev: np.ndarray | None = None

    @classmethod
    def from_buffer(cls, flat: np.ndarray, spans: dict[str, tuple], data_stop: int, certified: bool = False,
                    layout: Layout | None = None, **scalars: Any) -> Instance:
        """An instance whose array fields are views into ``flat`` at ``spans``.

        The QP's own arrays (:data:`QP_FIELDS`, read by every backend) are made
        at once, the others on first access.  ``scalars`` are the other
        fields; ``flat[:data_stop]`` is :meth:`qp_data`.
        ``certified`` and ``layout`` are what :meth:`certified` and
        :meth:`layout` return; they are not dataclass fields, so that
        ``dataclasses.replace`` gives an uncertified instance.
        """
        inst = cls.__new__(cls)
        inst.__dict__.update(scalars, _flat=flat, _spans=spans, _data=flat[:data_stop], _certified=certified)
        inst.__dict__.update({name: span_view(flat, spans[name]) for name in QP_FIELDS})
        if layout is not None:
            inst.__dict__["_layout"] = layout
        return inst

    def __getattr__(self, name: str) -> Any:
        """Create an array field from the output buffer (only called while it is missing)."""
        spans = self.__dict__.get("_spans")
        if spans is None or name not in spans:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = self.__dict__[name] = span_view(self.__dict__["_flat"], spans[name])
        return value

    def certified(self) -> bool:
        """Whether the compiled graph that built this instance vouched for it.

        True when its ``checksum`` was finite (every entry of P, q, A, b and of
        the box) and its ``convexity`` margin above :data:`CONVEXITY_MARGIN`
        (P positive definite), with the shapes and the ordered box that
        :meth:`Problem.instance` guarantees: backends may then skip their own
        checks (:func:`qpbench.backends.solution.check_instance`).  False for an
        instance built any other way, ``dataclasses.replace`` included.
        """
        return self.__dict__.get("_certified", False)

    def layout(self) -> Layout:
        """Sizes, finite bounds and nonzero patterns of P and A (:class:`Layout`).

        For an instance of :meth:`Problem.instance`, the problem's: P and A
        with CasADi's structural zeros left out, the same object every tick.
        Otherwise P and A are taken as dense.
        """
        layout = self.__dict__.get("_layout")
        if layout is None:
            dense = np.ones(self.P.shape, bool), np.ones(self.A.shape, bool)
            layout = self.__dict__["_layout"] = Layout.of(self.lb, self.ub, *dense)
        return layout

    def qp_data(self) -> np.ndarray:
        """``[vec(P); q; vec(A); b; lb; ub]`` (matrices column-major) as one vector; do not modify it."""
        data = self.__dict__.get("_data")
        if data is None:
            parts = [getattr(self, name).ravel(order="F") for name in QP_FIELDS]
            data = self.__dict__["_data"] = np.concatenate(parts)
        return data

    @property
    def n(self) -> int:
        """Number of QP variables."""
        return self.P.shape[0]

    @property
    def nq(self) -> int:
        """Number of joints (the length of qdot)."""
        return self.q_state.shape[0]

    @property
    def n_rcm(self) -> int:
        """Number of RCM equality rows (3 for ``paper``, 2 otherwise: projected normal to the shaft)."""
        return N_TASK if self.formulation == "paper" else N_TASK - 1

    @cached_property
    def W(self) -> np.ndarray:
        """KKT matrix of (25): ``[[P, -A^T], [A, 0]]`` over z = [x; lambda]."""
        n, m = self.P.shape[0], self.A.shape[0]
        W = np.zeros((n + m, n + m))
        W[:n, :n], W[:n, n:], W[n:, :n] = self.P, -self.A.T, self.A
        return W

    @cached_property
    def l(self) -> np.ndarray:  # noqa: E743 - the paper's symbol
        """Right-hand side of (25): ``[-q; b]`` (l11, l12, v_d, v_rcm, vec(I))."""
        return np.concatenate([-self.q, self.b])

    def diagnostics(self) -> dict[str, Any]:
        """Numerical properties of this instance (not on the per-tick path).

        Keys: ``mu``, ``rcm_error_mm``, ``min_eig_P``, ``rank_A``, ``rows_A``,
        ``cond_W``, ``eq_residual`` (least-squares residual of A x = b) and
        ``consistent`` (that residual below 1e-9 (1 + |b|)).
        """
        sv = np.linalg.svd(self.A, compute_uv=False)
        rank = int(np.sum(sv > 1e-10 * sv[0]))
        x_ls = np.linalg.lstsq(self.A, self.b, rcond=None)[0]
        residual = float(np.linalg.norm(self.A @ x_ls - self.b))
        return {
            "mu": self.mu,
            "rcm_error_mm": 1e3 * float(np.linalg.norm(self.rcm_error)),
            "min_eig_P": float(np.linalg.eigvalsh(self.P).min()),
            "rank_A": rank,
            "rows_A": int(self.A.shape[0]),
            "cond_W": float(np.linalg.cond(self.W)),
            "eq_residual": residual,
            "consistent": bool(residual < 1e-9 * (1 + np.linalg.norm(self.b))),
        }


@dataclass(frozen=True)
class Problem:
    """A scenario of problem (22): robot, trocar, trajectory, weights, formulation.

    Use :func:`load_problem` to create one.  Angles in rad, lengths in m.
    """

    name: str
    source: Path
    robot: Robot
    formulation: str
    kinematics: Kinematics = field(repr=False)
    q0: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    rcm: np.ndarray
    trajectory: Trajectory
    weights: dict[str, float]
    dt: float
    duration: float
    qdd_max: np.ndarray
    acceleration_bounds: bool | None
    settings: dict[str, dict[str, Any]] = field(repr=False)
    qp: FlatEvaluator = field(repr=False)
    params: np.ndarray = field(init=False, repr=False)
    _spans: dict[str, tuple] = field(init=False, repr=False)
    _mu_index: int = field(init=False, repr=False)
    _check_index: tuple[int, int] = field(init=False, repr=False)
    _data_stop: int = field(init=False, repr=False)
    _layout: Layout = field(init=False, repr=False)
    _no_command: np.ndarray = field(init=False, repr=False)

    @property
    def nq(self) -> int:
        """Number of joints, from the model."""
        return self.kinematics.nq

    @property
    def robot_file(self) -> Path:
        """The robot's URDF."""
        return self.robot.urdf

    @property
    def accelerations_bounded(self) -> bool:
        """Whether the joint box has the acceleration bounds: ``acceleration_bounds``, else the formulation's default."""
        if self.acceleration_bounds is None:
            return self.formulation in ACCELERATION_BOUNDED
        return self.acceleration_bounds

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired tip position and velocity ``(X_d(t), dX_d/dt(t))``."""
        return self.trajectory(t)

    def __post_init__(self) -> None:
        if self.qp.key != qp_key(self.formulation, self.trajectory):  # e.g. replace() with another trajectory type
            object.__setattr__(self, "qp", qp_evaluator(self.kinematics, self.formulation, self.trajectory))
        trajectory = self.trajectory.parameters()
        qdd_max = self.qdd_max if self.accelerations_bounded else np.full(self.nq, np.inf)
        values = {"r_rcm": self.rcm, "w_tip": DEFAULT_TIP_WEIGHT, **self.weights, "q_min": self.q_min,
                  "q_max": self.q_max, "qd_max": self.qd_max, "qdd_max": qdd_max, "dt": self.dt, "trajectory": trajectory}
        params = param_layout(self.nq, trajectory.size).pack(values)
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "_no_command", np.zeros(self.nq))
        spans = self.qp.spans
        object.__setattr__(self, "_spans", {name: spans[output] for name, output in ARRAY_OUTPUTS.items()})
        object.__setattr__(self, "_mu_index", spans["mu"][0])
        object.__setattr__(self, "_check_index", (spans["checksum"][0], spans["convexity"][0]))
        object.__setattr__(self, "_data_stop", spans["ub"][1])  # P, q, A, b, lb, ub come first
        # Which bounds are finite depends on the limits only, not on the state: one layout per problem.
        flat = self.qp(self.q0, self._no_command, 0.0, params)
        lb, ub = (flat[spans[k][0] : spans[k][1]] for k in ("lb", "ub"))
        object.__setattr__(self, "_layout", Layout.of(lb, ub, self.qp.structure["P"], self.qp.structure["A"]))

    def with_formulation(self, formulation: str) -> "Problem":
        """The same scenario in another formulation."""
        check_formulation(formulation)
        return replace(self, formulation=formulation, qp=qp_evaluator(self.kinematics, formulation, self.trajectory))

    def box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Merged joint box Omega on qdot at ``q`` (the first nq entries of lb, ub).

        :func:`qpbench.model.qp.merged_box` evaluated in numpy: the compiled graph's formula, the same numbers.
        """
        return merged_box(q, self.q_min, self.q_max, self.qd_max, self.weights["alpha"], xp=np)

    def instance(self, q: np.ndarray, t: float, qdot_prev: np.ndarray | None = None) -> Instance:
        """Problem (22) at joint angles ``q`` (rad) and time ``t`` (s): one compiled call.

        ``qdot_prev`` is the previous command (rad/s; zeros by default), read
        only by formulations with acceleration bounds.  The same call checks
        the instance (:meth:`Instance.certified`).
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"q must be {self.nq} finite joint angles, got {q!r}")
        prev = self._no_command if qdot_prev is None else qdot_prev
        flat = self.qp(q, prev, t, self.params).copy()
        checksum, convexity = flat[self._check_index[0]], flat[self._check_index[1]]
        finite = math.isfinite(checksum)
        if not finite:  # a non-finite q or t makes every output so
            if not np.isfinite(q).all():
                raise ValueError(f"q must be {self.nq} finite joint angles, got {q!r}")
            if not math.isfinite(t):
                raise ValueError(f"t must be a finite time in seconds, got {t!r}")
        mu = float(flat[self._mu_index])
        if self.formulation in CONDENSED_FORMS and mu < SINGULAR_MU:
            raise SingularConfiguration(f"J_T J_T^T is singular (mu = {mu:.1e}): the {self.formulation} form is "
                                        "undefined here")
        return Instance.from_buffer(flat, self._spans, self._data_stop, finite and convexity > CONVEXITY_MARGIN,
                                    self._layout, formulation=self.formulation, t=float(t), q_state=q, mu=mu,
                                    qdot_prev=prev)


def qp_evaluator(kinematics: Kinematics, formulation: str, trajectory: Trajectory) -> FlatEvaluator:
    """The compiled QP function of ``formulation`` (SX evaluation if ``QPBENCH_NO_CODEGEN`` is set).

    It serves every trajectory of ``trajectory``'s structure; :func:`qp_key` tags it.
    """
    function = build_qp_function(kinematics, formulation, trajectory)
    evaluator = compile_function(function, compile=not os.environ.get("QPBENCH_NO_CODEGEN"))
    evaluator.key = qp_key(formulation, trajectory)
    return evaluator


def qp_key(formulation: str, trajectory: Trajectory) -> tuple:
    """What a compiled QP function is specific to: the formulation and the trajectory's structure."""
    return (formulation, trajectory.structure())


def check_formulation(formulation: str) -> None:
    """Raise ``ValueError`` unless ``formulation`` is one of :data:`FORMULATIONS`."""
    if formulation not in FORMULATIONS:
        raise ValueError(f"unknown formulation {formulation!r}; choose one of {', '.join(FORMULATIONS)}")


def resolve_problem_path(name_or_path: str | Path) -> Path:
    """A scenario name in ``problems/`` (``sinusoid``) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return path
    candidate = problems_dir() / f"{name_or_path}.toml"
    if not candidate.exists():
        raise ScenarioError(f"unknown problem {str(name_or_path)!r}; available: {', '.join(list_problems())}")
    return candidate


def list_problems() -> list[str]:
    """Names of the scenario files shipped in ``problems/``."""
    return sorted(p.stem for p in problems_dir().glob("*.toml"))


def load_problem(name_or_path: str | Path, formulation: str | None = None, seed: int | None = None) -> Problem:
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
    q_min, q_max, qd_max = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy(), model.velocityLimit.copy()
    weights = dict(s["weights"])
    if weights["alpha"] * top["dt"] > 1.0:
        raise ScenarioError(f"{path}: [weights] alpha: alpha * dt must be <= 1 (got {weights['alpha'] * top['dt']:g})")
    q_nominal = np.array(_per_joint(top["q0"], nq, robot, f"{path}: q0"))
    qdd_max = _acceleration_limits(s["limits"], robot, nq, path)
    _check_inside(q_nominal, q_min, q_max, f"{path}: q0")
    _controller_gains(s["controller"], robot, nq, path)
    effects.check(s, nq, {frame.name for frame in model.frames}, str(path))
    rcm = _trocar(s["trocar"], kin, q_nominal, path)
    start = kin(q_nominal, rcm)["tip"]
    check = tip_motion_check(kin, q_nominal, rcm, qd_max, qdd_max if np.isfinite(qdd_max).all() else None)
    trajectory = make_trajectory(s["trajectory"], Context(start, path, check))
    return Problem(
        name=top.get("name", path.stem), source=path, robot=robot, formulation=formulation,
        kinematics=kin, q0=q_nominal, q_min=q_min, q_max=q_max, qd_max=qd_max, rcm=rcm, trajectory=trajectory,
        weights=weights, dt=top["dt"], duration=top["duration"], qdd_max=qdd_max,
        acceleration_bounds=s["limits"].get("acceleration_bounds"), settings=s,
        qp=qp_evaluator(kin, formulation, trajectory),
    )


def _robot_model(robot: Robot, frames: dict[str, str], path: Path) -> tuple[pin.Model, Kinematics]:
    """Pinocchio's model of the robot's URDF and the CasADi kinematics with the scenario's frame names."""
    try:
        model = pin.buildModelFromUrdf(str(robot.urdf))
    except (RuntimeError, ValueError) as exc:
        raise ScenarioError(f"{path}: robot: Pinocchio cannot read {robot.urdf} ({str(exc).splitlines()[0]})") from None
    names = {**robot.frames, **frames}
    missing = [key for key, name in names.items() if not model.existFrame(name)]
    if missing:
        where = "[frames]" if any(k in frames for k in missing) else f"robot {robot.name!r}"
        raise ScenarioError(f"{path}: {where} {missing[0]}: {robot.urdf.name} has no frame {names[missing[0]]!r}")
    try:
        kin = build_kinematics(robot.urdf, wrist=names["wrist"], tip=names["tip"], flange=names["flange"])
    except ValueError as exc:
        raise ScenarioError(f"{path}: robot: {exc}") from None
    return model, kin


def _per_joint(values: list[float], nq: int, robot: Robot, where: str) -> list[float]:
    """``values`` if it has one entry per joint, else an error naming ``where``."""
    if len(values) != nq:
        raise ScenarioError(f"{where}: expected a list of {nq} numbers (one per joint of {robot.name}), got {values!r}")
    return values


def _acceleration_limits(limits: dict[str, Any], robot: Robot, nq: int, path: Path) -> np.ndarray:
    """Joint acceleration limits (rad/s^2): ``[limits] acceleration``, else the robot data's, else infinite.

    Bounds switched on (``acceleration_bounds = true``, or formulation ``soft``)
    with no limit known is an error naming the key.
    """
    if "acceleration" in limits:
        values = np.array(_per_joint(limits["acceleration"], nq, robot, f"{path}: [limits] acceleration"))
        if (values <= 0).any():
            raise ScenarioError(f"{path}: [limits] acceleration: every limit must be positive, got {values.tolist()}")
        return values
    if robot.acceleration is not None:
        return np.asarray(robot.acceleration, dtype=float)
    if limits.get("acceleration_bounds"):
        raise ScenarioError(f"{path}: [limits] acceleration_bounds: robot {robot.name!r} has no acceleration limits; "
                            "give [limits] acceleration")
    return np.full(nq, np.inf)


def _controller_gains(controller: dict[str, Any], robot: Robot, nq: int, path: Path) -> None:
    """Fill ``[controller] kp, kd`` from the robot data where the scenario gives none; check their lengths."""
    for key in ("kp", "kd"):
        if key not in controller and key in robot.controller:
            controller[key] = robot.controller[key]
        if key in controller:
            _per_joint(controller[key], nq, robot, f"{path}: [controller] {key}")


def tip_motion_check(kin: Kinematics, q: np.ndarray, r_rcm: np.ndarray, qd_max: np.ndarray,
                     qdd_max: np.ndarray | None) -> LimitCheck:
    """A load-time check of a tip path against the joint limits, linearized at the start configuration ``q``.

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

    def check(times: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, where: str) -> None:
        for what, tip, limit, unit in (("speed", velocity, qd_max, "rad/s"), ("acceleration", acceleration, qdd_max, "rad/s^2")):
            if limit is None:
                continue
            joints = tip @ tip_to_joints.T
            ratio = np.abs(joints) / limit
            k_bad, j_bad = np.unravel_index(np.argmax(ratio), ratio.shape)
            if ratio[k_bad, j_bad] > 1.0:
                raise ScenarioError(
                    f"{where}: the tip {what} {np.linalg.norm(tip[k_bad]):.3g} at t = {times[k_bad]:.3f} s needs joint "
                    f"{j_bad + 1} at {joints[k_bad, j_bad]:.3g} {unit}, beyond its limit {limit[j_bad]:.3g} "
                    "(checked at q0; set [trajectory] check_limits = false to run it anyway)")

    return check


def _check_inside(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, where: str) -> None:
    outside = np.flatnonzero((q < q_min) | (q > q_max))
    if outside.size:
        i = int(outside[0])
        raise ScenarioError(
            f"{where}: joint {i + 1} at {q[i]:.4f} rad is outside its limits [{q_min[i]:.4f}, {q_max[i]:.4f}]"
        )


def _trocar(spec: dict[str, Any], kin: Kinematics, q0: np.ndarray, path: Path) -> np.ndarray:
    """Trocar point r_rcm: given, or ``insertion`` metres back from the tip along the shaft at q0."""
    k = kin(q0, np.zeros(3))
    axis = (k["tip"] - k["wrist"]) / kin.d
    if "insertion" in spec:
        if spec["insertion"] >= kin.d:
            raise ScenarioError(f"{path}: [trocar] insertion: must be shorter than the shaft ({kin.d:.3f} m)")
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
