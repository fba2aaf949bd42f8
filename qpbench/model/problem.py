"""Problem (22) of Hu et al. for a scenario.

Robot, trocar, trajectory, weights, formulation, compiled graph.

:func:`qpbench.model.loading.load_problem` reads a scenario file, builds the
CasADi kinematics once and returns a :class:`Problem`; ``Problem.instance(q,
t)`` evaluates the kinematics with one compiled-function call and assembles,
for one control tick, the QP in qpsolvers' convention
(:class:`~qpbench.model.instance.Instance`)::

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
    (:func:`qpbench.model.bounds.reachable_rcm_target`): feasible at every state, so
    the robot never holds because the tip or the trocar is out of reach.
``hierarchy``
    the levels of the strict hierarchy RCM > tip > manipulability as one QP's data.
``vfi``
    ``soft``'s tip slack with the RCM a tolerance: the vector-field inequality
    dD/dt <= -eta (D - r^2) on D = |E_rcm|^2 (``[trocar] radius`` r, ``eta``;
    :func:`qpbench.model.rows.vfi_row`), x = [qdot; s_tip; s], s >= 0 its slack.

Every formulation can have the acceleration bounds
``|qdot - qdot_prev| <= qdd_max dt`` (``[limits] acceleration_bounds``).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.model.codegen import FlatEvaluator, compile_function
from qpbench.model.instance import (
    ARRAY_OUTPUTS,
    CONVEXITY_MARGIN,
    SINGULAR_MU,
    Instance,
    Layout,
    SingularConfiguration,
)
from qpbench.model.kinematics import Kinematics
from qpbench.model.qp import build_qp_function, param_layout
from qpbench.model.bounds import merged_box
from qpbench.model.robots import Robot
from qpbench.model.scenario import (
    ACCELERATION_BOUNDED,
    CONDENSED_FORMS,
    DEFAULT_TIP_WEIGHT,
    FORMULATIONS,
    TOLERANCE_FORMS,
)
from qpbench.model.sections import Sections
from qpbench.model.trajectories import Trajectory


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
    file_sections: dict[str, dict[str, Any]] = field(repr=False)
    #: The compiled evaluator of the QP's data at a state (:func:`qpbench.model.qp.qp_evaluator`);
    #: ``qp`` until 0.x, kept as a deprecated alias (issue 22: it is no QP).
    evaluator: FlatEvaluator = field(repr=False)
    #: The seed of the initial state (:func:`qpbench.model.initial.apply`; 0 for the nominal
    #: problem).
    seed: int = 0
    #: The typed sections of the scenario file (:class:`qpbench.model.sections.Sections`), made from
    #: ``file_sections``.
    sections: Sections = field(init=False, repr=False)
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
        """Whether the joint box has the acceleration bounds.

        ``acceleration_bounds``, else the formulation's default.
        """
        if self.acceleration_bounds is None:
            return self.formulation in ACCELERATION_BOUNDED
        return self.acceleration_bounds

    @property
    def rcm_radius(self) -> float:
        """The RCM tolerance r of the formulation (m): ``[trocar] radius`` for ``vfi``, else 0.

        The formulations that keep the RCM an equality aim at the shaft through the trocar
        (r = 0); the safety verdict allows ``[safety] rcm_mm`` beyond r (:mod:`qpbench.sim.safety`).
        """
        return self.sections.trocar.radius if self.formulation in TOLERANCE_FORMS else 0.0

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired tip position and velocity ``(X_d(t), dX_d/dt(t))``."""
        return self.trajectory(t)

    @property
    def settings(self) -> dict[str, dict[str, Any]]:
        """Deprecated name of :attr:`file_sections` (the scenario file's sections as validated)."""
        warnings.warn(
            "Problem.settings is deprecated: use Problem.sections (typed) or Problem.file_sections",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.file_sections

    def __post_init__(self) -> None:
        object.__setattr__(self, "sections", Sections.of(self.file_sections))
        if self.evaluator.key != qp_key(
            self.formulation, self.trajectory
        ):  # e.g. replace() with another trajectory type
            object.__setattr__(
                self, "qp", qp_evaluator(self.kinematics, self.formulation, self.trajectory)
            )
        trajectory = self.trajectory.parameters()
        qdd_max = self.qdd_max if self.accelerations_bounded else np.full(self.nq, np.inf)
        values = {
            "r_rcm": self.rcm,
            "w_tip": DEFAULT_TIP_WEIGHT,
            **self.weights,
            "q_min": self.q_min,
            "q_max": self.q_max,
            "qd_max": self.qd_max,
            "qdd_max": qdd_max,
            "dt": self.dt,
            "radius": self.sections.trocar.radius,
            "eta": self.sections.trocar.eta,
            "w_c": self.sections.trocar.centering,
            "trajectory": trajectory,
        }
        params = param_layout(self.nq, trajectory.size).pack(values)
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "_no_command", np.zeros(self.nq))
        spans = self.evaluator.spans
        object.__setattr__(
            self, "_spans", {name: spans[output] for name, output in ARRAY_OUTPUTS.items()}
        )
        object.__setattr__(self, "_mu_index", spans["mu"][0])
        object.__setattr__(self, "_check_index", (spans["checksum"][0], spans["convexity"][0]))
        object.__setattr__(self, "_data_stop", spans["ub"][1])  # P, q, A, b, lb, ub come first
        # Which bounds are finite depends on the limits only, not on the state: one layout per
        # problem.
        flat = self.evaluator(self.q0, self._no_command, 0.0, params)
        lb, ub = (flat[spans[k][0] : spans[k][1]] for k in ("lb", "ub"))
        object.__setattr__(
            self,
            "_layout",
            Layout.of(lb, ub, self.evaluator.structure["P"], self.evaluator.structure["A"]),
        )

    @property
    def qp(self) -> FlatEvaluator:
        """Deprecated name of :attr:`evaluator` (the compiled evaluator, not a QP)."""
        warnings.warn(
            "Problem.qp is deprecated: use Problem.evaluator", DeprecationWarning, stacklevel=2
        )
        return self.evaluator

    def with_formulation(self, formulation: str) -> "Problem":
        """The same scenario in another formulation."""
        check_formulation(formulation)
        return replace(
            self,
            formulation=formulation,
            evaluator=qp_evaluator(self.kinematics, formulation, self.trajectory),
        )

    def box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Merged joint box Omega on qdot at ``q`` (the first nq entries of lb, ub).

        :func:`qpbench.model.bounds.merged_box` evaluated in numpy: the compiled graph's
        formula, the same numbers.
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
        flat = self.evaluator(q, prev, t, self.params).copy()
        checksum, convexity = flat[self._check_index[0]], flat[self._check_index[1]]
        finite = math.isfinite(checksum)
        if not finite:  # a non-finite q or t makes every output so
            if not np.isfinite(q).all():
                raise ValueError(f"q must be {self.nq} finite joint angles, got {q!r}")
            if not math.isfinite(t):
                raise ValueError(f"t must be a finite time in seconds, got {t!r}")
        mu = float(flat[self._mu_index])
        if self.formulation in CONDENSED_FORMS and mu < SINGULAR_MU:
            raise SingularConfiguration(
                f"J_T J_T^T is singular (mu = {mu:.1e}): the {self.formulation} form is "
                "undefined here"
            )
        return Instance.from_buffer(
            flat,
            self._spans,
            self._data_stop,
            finite and convexity > CONVEXITY_MARGIN,
            self._layout,
            formulation=self.formulation,
            t=float(t),
            q_state=q,
            mu=mu,
            qdot_prev=prev,
        )


def qp_evaluator(kinematics: Kinematics, formulation: str, trajectory: Trajectory) -> FlatEvaluator:
    """The compiled QP function of ``formulation`` (SX evaluation if ``QPBENCH_NO_CODEGEN`` is set).

    It serves every trajectory of ``trajectory``'s structure; :func:`qp_key` tags it.
    """
    function = build_qp_function(kinematics, formulation, trajectory)
    evaluator = compile_function(function, compile=not os.environ.get("QPBENCH_NO_CODEGEN"))
    evaluator.key = qp_key(formulation, trajectory)
    return evaluator


def qp_key(formulation: str, trajectory: Trajectory) -> tuple:
    """What a compiled QP function is specific to: the formulation, the trajectory's structure."""
    return (formulation, trajectory.structure())


def check_formulation(formulation: str) -> None:
    """Raise ``ValueError`` unless ``formulation`` is one of :data:`FORMULATIONS`."""
    if formulation not in FORMULATIONS:
        raise ValueError(
            f"unknown formulation {formulation!r}; choose one of {', '.join(FORMULATIONS)}"
        )
