"""Plants of the closed loop: what turns the commanded qdot into the next state.

Three plants share one interface (:class:`Plant`): ``reset(q0)``, then once per
control period ``apply(qdot_cmd)``; between calls the measured state is read
from the attributes ``q``, ``qdot`` (joint angles and velocities) and
``tip``, ``wrist`` (the ``tool_tip`` and ``wrist`` body positions).  These
are views into MuJoCo's ``MjData``, updated in place: copy what you keep
(``read_state`` copies q and qdot in one call; ``body_positions`` gives the
tip and wrist positions at recorded joint angles, after a run).

``kinematic`` (:class:`KinematicPlant`)
    ``q += qdot_cmd * dt`` (exact for a command held over the period) and
    ``qdot = qdot_cmd``: no dynamics, so the loop shows the solver alone.
``dynamic`` (:class:`MujocoPlant`, the default)
    MuJoCo simulates the arm and tool with their masses and inertias, built
    from the same URDF as the kinematics.  A joint impedance controller with
    inverse-dynamics feedforward turns the command into motor torques
    (see :class:`MujocoPlant` and ``docs/harness.md``).
``stiff`` (:class:`StiffPlant`)
    The dynamic plant with the LWR4+'s stiffest joint impedance (5000 Nm/rad)
    instead of Table I's gains, evaluated at an inner rate: what stiffer
    joints would do (``qpbench.experiments.floor``).

All plants measure ``tip`` and ``wrist`` with MuJoCo's forward kinematics
of that URDF, so every metric of the harness comes from MuJoCo's state.

Plant effects (:mod:`qpbench.model.effects`): the scenario's ``[sensor]`` makes
:meth:`Plant.measure` return encoder readings instead of the true q (every
plant); ``[disturbance]`` (an external force) and ``[model_error]`` (tool
mass, joint friction and damping in the simulated robot, not in the
feedforward) need a MuJoCo plant, and the kinematic one refuses them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from qpbench.model.effects import ModelError
from qpbench.model.scenario import physics_steps
from qpbench.model.sections import check_plant

if TYPE_CHECKING:
    from qpbench.model.problem import Problem

#: Body names (URDF links) whose positions the metrics use.
TIP_BODY, WRIST_BODY = "tool_tip", "wrist"
#: What :meth:`Plant.read_state` copies: ``[qpos; qvel]`` (``mj_getState`` signature).
_STATE = int(mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_QVEL)


def build_model(
    robot_file: Path, physics_dt: float, model_error: ModelError | None = None
) -> mujoco.MjModel:
    """MuJoCo model of the URDF with one torque motor per joint.

    MuJoCo's URDF import keeps the joint position limits (enforced as
    constraints) and turns each URDF ``effort`` into the joint's actuator
    force range, but creates no actuators and drops velocity limits.  This
    adds a direct-drive motor (gear 1, force = ctrl, clamped to the effort
    limit) on every joint and sets the physics step; gravity stays on.
    The URDF's ``<mujoco><compiler fusestatic="false"/></mujoco>`` keeps the
    fixed links (wrist, flange, tool, tool_tip) as bodies.

    ``model_error`` (the scenario's ``[model_error]``) makes the *true*
    robot: ``tool_mass`` added to the ``tool_tip`` body's mass (a point mass
    at its centre of mass), ``friction`` and ``damping`` set as the joints'
    ``frictionloss`` and ``damping``.
    """
    spec = mujoco.MjSpec.from_file(str(robot_file))
    spec.option.timestep = physics_dt
    for joint in spec.joints:
        spec.add_actuator(
            name=f"{joint.name}_motor", target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
    if model_error is not None:
        joints = list(spec.joints)
        friction, damping = (
            model_error.per_joint(name, len(joints)) for name in ("friction", "damping")
        )
        for joint, f, c in zip(joints, friction, damping):
            viscous = np.array(joint.damping)  # [linear, polynomial terms] in MuJoCo >= 3.4
            viscous[0] = c
            joint.frictionloss, joint.damping = float(f), viscous
        if model_error.tool_mass:
            spec.body(TIP_BODY).mass += model_error.tool_mass
    return spec.compile()


def effort_limits(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper joint torque limits (Nm) of MuJoCo's joints; infinite where none is set."""
    limited = model.jnt_actfrclimited.astype(bool)
    lo = np.where(limited, model.jnt_actfrcrange[:, 0], -np.inf)
    hi = np.where(limited, model.jnt_actfrcrange[:, 1], np.inf)
    return lo, hi


class Plant:
    """A simulated robot driven by joint-velocity commands, one control period at a time.

    Attributes
    ----------
    name : str
        ``"kinematic"`` or ``"dynamic"``.
    q, qdot : ndarray
        Measured joint angles (rad) and velocities (rad/s), views updated in place.
    tip, wrist : ndarray
        Positions (m, base frame) of the ``tool_tip`` and ``wrist`` bodies.
    saturated : bool
        Whether some joint's torque was clipped at its effort limit in the
        last period (always False on the kinematic plant).
    """

    name = ""

    def __init__(
        self, problem: Problem, physics_dt: float, model_error: ModelError | None = None
    ) -> None:
        check_plant(problem.sections, self.name, str(problem.source))
        self.dt = problem.dt
        self.model = build_model(problem.robot_file, physics_dt, model_error)
        self.data = mujoco.MjData(self.model)
        _check_joints(self.model, problem)
        self.q, self.qdot = self.data.qpos, self.data.qvel
        self._bodies = (_body_id(self.model, TIP_BODY), _body_id(self.model, WRIST_BODY))
        self.tip, self.wrist = (self.data.xpos[body] for body in self._bodies)
        self.sensor = None if problem.sections.sensor is None else problem.sections.sensor.sensor()
        self.saturated = False

    def reset(self, q0: np.ndarray) -> None:
        """Start at rest at joint angles ``q0`` (and restart the sensor's noise sequence)."""
        mujoco.mj_resetData(self.model, self.data)
        self.q[:] = q0
        mujoco.mj_forward(self.model, self.data)
        self.saturated = False
        if self.sensor is not None:
            self.sensor.reset()

    def measure(self, q: np.ndarray) -> np.ndarray:
        """What the controller reads of the true joint angles ``q``.

        ``q`` itself (no copy) without ``[sensor]``.

        With a ``[sensor]`` section, a new array of encoder readings
        (:class:`qpbench.model.effects.Sensor`); call it once per tick, in order:
        the noise is a sequence.
        """
        return q if self.sensor is None else self.sensor.measure(q)

    def apply(self, qdot_cmd: np.ndarray) -> None:  # pragma: no cover - abstract
        """Hold the finite command ``qdot_cmd`` (rad/s) for one control period."""
        raise NotImplementedError

    def read_state(self, out: np.ndarray) -> None:
        """Copy the measured ``[q; qdot]`` into ``out`` in one MuJoCo call.

        2 nq floats, contiguous.
        """
        mujoco.mj_getState(self.model, self.data, out, _STATE)

    def body_positions(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``tool_tip`` and ``wrist`` positions (m, base frame) at every row of ``q`` (n, nq).

        MuJoCo's forward kinematics (``mj_kinematics``, which ``mj_step1``
        and ``mj_forward`` run too) on a scratch ``MjData``: at the joint
        angles the plant had, the values its ``tip`` and ``wrist`` read then,
        bit for bit.  The plant's own state is untouched.
        """
        data = mujoco.MjData(self.model)
        qpos, xpos = data.qpos, data.xpos
        tip, wrist = np.empty((len(q), 3)), np.empty((len(q), 3))
        tip_body, wrist_body = self._bodies
        for k, q_k in enumerate(q):
            qpos[:] = q_k
            mujoco.mj_kinematics(self.model, data)
            tip[k], wrist[k] = xpos[tip_body], xpos[wrist_body]
        return tip, wrist


class KinematicPlant(Plant):
    """Ideal velocity-controlled robot: ``q(t + dt) = q(t) + qdot_cmd dt``, exactly."""

    name = "kinematic"

    def __init__(self, problem: Problem) -> None:
        super().__init__(
            problem, physics_dt=min(problem.dt, 1e-3)
        )  # refuses [disturbance], [model_error]
        self._step = np.zeros(problem.q0.shape)

    def apply(self, qdot_cmd: np.ndarray) -> None:
        np.multiply(qdot_cmd, self.dt, out=self._step)
        self.q += self._step
        self.qdot[:] = qdot_cmd
        mujoco.mj_kinematics(self.model, self.data)


class MujocoPlant(Plant):
    """MuJoCo dynamics under a joint impedance controller with inverse-dynamics feedforward.

    Reference: a first-order hold of the command.  Over the control period
    the reference velocity ramps from the previous command to ``qdot_cmd``,
    ``qdd_ref = (qdot_cmd - qd_ref) / dt``, and ``q_ref`` integrates it
    exactly; the reference thus reaches each command at the end of its period
    (half a period of delay on average) with a bounded acceleration.

    Law, once per control period (1 kHz, the LWR4+'s FRI rate), the torque
    being held over the period's physics steps::

        tau = M(q) qdd_ref + bias(q, qd) + K_N2 (q_ref - q) + K_D2 (qd_ref - qd)

    with ``M`` MuJoCo's joint-space inertia (``mj_mulM``) and ``bias`` its
    ``qfrc_bias`` (Coriolis, centrifugal and gravity) at the measured state;
    tau is clipped to the URDF effort limits (which MuJoCo would also apply,
    but it resets the simulation on a control above 1e10).  Table I's joint gains
    K_N2 (Nm/rad) and K_D2 (Nm s/rad) are used as they are (scenario
    ``[controller] kp``, ``kd``): the feedforward being exact, the joint
    errors obey ``M e'' + K_D2 e' + K_N2 e = 0`` and stay at the level of the
    discretisation until torques saturate (a large or held command).

    ``self.saturated`` says whether the clip changed some joint's torque.

    ``mj_step1`` is run after every period, so that ``tip``, ``wrist``, M and
    the bias always belong to the current state.  The impedance term is one
    matrix product, ``[K_N2 K_D2] [q_ref - q; qd_ref - qd]`` (the state read
    with ``mj_getState``), and every vector is preallocated: a period costs the
    physics and a dozen small numpy calls.

    Plant effects.  With ``[model_error]`` MuJoCo steps the true robot
    (:func:`build_model` with the error) while M and the bias of the
    feedforward come from the nominal model, evaluated at the measured state
    on a second ``MjData`` (``mj_fwdPosition``, ``mj_fwdVelocity``): the
    controller's knowledge, so that the error is not cancelled.  With
    ``[disturbance]`` the force ``F(k dt)`` (:class:`qpbench.model.effects.Disturbance`)
    is set in ``xfrc_applied`` of its body at the start of period ``k`` and
    held over the period.  Without them the period is the one above, unchanged.
    """

    name = "dynamic"

    def __init__(
        self,
        problem: Problem,
        kp: np.ndarray | None = None,
        kd: np.ndarray | None = None,
        physics_dt: float | None = None,
    ) -> None:
        ctrl = problem.sections.controller
        physics_dt = ctrl.physics_dt if physics_dt is None else physics_dt
        self.substeps = physics_steps(problem.dt, physics_dt)
        model_error = problem.sections.model_error
        super().__init__(problem, physics_dt, model_error)
        nq = self.model.nv
        self.kp = joint_gains(ctrl.kp if kp is None else kp, nq, "kp")
        self.kd = joint_gains(ctrl.kd if kd is None else kd, nq, "kd")
        self._ref = np.zeros(2 * nq)  # [q_ref; qd_ref], against the state [q; qd]
        self.q_ref, self.qd_ref, self.qdd_ref = self._ref[:nq], self._ref[nq:], np.zeros(nq)
        self._state, self._error = np.zeros(2 * nq), np.zeros(2 * nq)
        self._gains = np.hstack([np.diag(self.kp), np.diag(self.kd)])  # [K_N2 K_D2]
        self._a, self._tau = np.zeros(nq), np.zeros(nq)
        self._inv_dt, self._half_dt = np.full(nq, 1.0 / self.dt), np.full(nq, 0.5 * self.dt)
        self._tau_min, self._tau_max = effort_limits(self.model)
        self._ctrl = self.data.ctrl
        # The model of the feedforward: the simulated one, or the nominal one beside a model error.
        self._nominal = None
        if model_error is not None:
            nominal = build_model(problem.robot_file, physics_dt)
            self._nominal = (nominal, mujoco.MjData(nominal))
        self._ff_model, self._ff_data = self._nominal or (self.model, self.data)
        self._bias = self._ff_data.qfrc_bias
        self.disturbance = problem.sections.disturbance
        self._tick = 0
        if self.disturbance is not None:
            self._force = self.data.xfrc_applied[_body_id(self.model, self.disturbance.body), :3]

    def reset(self, q0: np.ndarray) -> None:
        super().reset(q0)  # mj_forward: M and the bias of the initial state are ready
        self.q_ref[:] = q0
        self.qd_ref[:] = 0.0
        self._tick = 0

    def apply(self, qdot_cmd: np.ndarray) -> None:
        m, d, tau, qdd_ref, ctrl = self.model, self.data, self._tau, self.qdd_ref, self._ctrl
        if self._nominal is not None:
            self._nominal_state()
        if self.disturbance is not None:
            self._force[:] = self.disturbance.force(self._tick * self.dt)
            self._tick += 1
        np.subtract(qdot_cmd, self.qd_ref, out=qdd_ref)
        np.multiply(qdd_ref, self._inv_dt, out=qdd_ref)
        mujoco.mj_mulM(self._ff_model, self._ff_data, tau, qdd_ref)
        tau += self._bias
        tau += self._impedance()
        np.maximum(tau, self._tau_min, out=ctrl)  # the effort limits (np.clip costs twice as much)
        np.minimum(ctrl, self._tau_max, out=ctrl)
        self.saturated = ctrl.tolist() != tau.tolist()  # a fifth of the cost of (ctrl != tau).any()
        mujoco.mj_step2(m, d)
        if self.substeps > 1:
            mujoco.mj_step(m, d, self.substeps - 1)
        mujoco.mj_step1(m, d)
        # q_ref integrates the velocity ramp exactly: the trapezoid of its ends.
        increment = np.add(self.qd_ref, qdot_cmd, out=self._a)
        np.multiply(increment, self._half_dt, out=increment)
        self.q_ref += increment
        self.qd_ref[:] = qdot_cmd

    def _nominal_state(self) -> None:
        """M and the bias of the nominal model at the measured state.

        On the feedforward's ``MjData``.
        """
        assert self._nominal is not None  # called only where [model_error] made a nominal model
        model, data = self._nominal
        data.qpos[:], data.qvel[:] = self.q, self.qdot
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fwdVelocity(model, data)

    def _impedance(self) -> np.ndarray:
        """``K_N2 (q_ref - q) + K_D2 (qd_ref - qd)``, in ``self._a``."""
        mujoco.mj_getState(self.model, self.data, self._state, _STATE)
        np.subtract(self._ref, self._state, out=self._error)
        return np.dot(self._gains, self._error, out=self._a)


def _body_id(model: mujoco.MjModel, name: str) -> int:
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if body < 0:
        raise ValueError(
            f"robot model has no body {name!r} (is fusestatic off in the URDF's <mujoco> tag?)"
        )
    return body


def _check_joints(model: mujoco.MjModel, problem: Problem) -> None:
    """MuJoCo's joints must be the problem's, in the same order (compared by their limits)."""
    if model.nq != problem.q0.size or model.nv != model.nq:
        raise ValueError(
            f"{problem.robot_file.name}: MuJoCo sees {model.nq} joint coordinates, "
            f"expected {problem.q0.size} hinges"
        )
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    if not (np.allclose(lo, problem.q_min) and np.allclose(hi, problem.q_max)):
        raise ValueError(
            f"{problem.robot_file.name}: MuJoCo's joint limits differ from Pinocchio's"
        )


def joint_gains(values: object, n: int, key: str) -> np.ndarray:
    """``[controller] key`` as ``n`` finite non-negative joint gains.

    ``ValueError`` naming the key otherwise.
    """
    if values is None:
        raise ValueError(
            f"[controller] {key}: the dynamic plant needs joint gains; the robot data gives none, "
            "so set them in the scenario"
        )
    gains = np.asarray(values, dtype=float)
    if gains.shape != (n,) or not np.all(np.isfinite(gains)) or np.any(gains < 0):
        raise ValueError(
            f"[controller] {key} must be {n} finite non-negative gains, got {values!r}"
        )
    return gains
