"""The stiff plant: the LWR4+'s stiffest joint impedance, for the plant floors.

See ``docs/harness.md``, *Stiff plant*.

:class:`StiffPlant` is the MuJoCo plant (:class:`qpbench.sim.plant.MujocoPlant`)
with every joint at :data:`STIFF_KP` (5000 Nm/rad, ``max_stiffness`` of the
CentroEPiaggio LWR4+ description, the range of FRI's stiffness command) and a
damping ratio :data:`STIFF_DAMPING_RATIO` (0.7, the KRL script's
``axisdamping``), its control law recomputed :func:`inner_steps` times per
period: a 1 ms hold is unstable at that stiffness.
"""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np

from qpbench.model.problem import Problem
from qpbench.sim.catalog import STIFF_KP
from qpbench.sim.plant import MujocoPlant, build_model, joint_gains


#: Damping ratio of the ``stiff`` plant: the KUKA controller's normalized joint damping, 0.7 (the
#: ``$stiffness.axisdamping`` of the same package's ``krl/ros_control.src``).
STIFF_DAMPING_RATIO = 0.7


#: The inner step h of the ``stiff`` plant keeps ``h omega_max`` and ``h max eig(M^-1 K_D)`` at
#: most this, half the limit 2 of an explicit (held) spring or damper.
STIFF_STEP_MARGIN = 1.0


def damped_gains(
    inertia: np.ndarray, stiffness: float, damping_ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """Joint stiffness ``stiffness`` on every joint, and the damping of ratio ``damping_ratio``.

    ``K_D,j = 2 zeta sqrt(K_j M_jj)``: the damping of a second-order joint
    ``M_jj e'' + K_D,j e' + K_j e = 0`` with ratio ``zeta``, ``M`` being
    ``inertia`` (the nominal joint-space inertia at q0, :func:`joint_inertia`).
    """
    kp = np.full(inertia.shape[0], float(stiffness))
    return kp, 2.0 * damping_ratio * np.sqrt(kp * np.diag(inertia))


def joint_inertia(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """MuJoCo's joint-space inertia matrix M(q) (``mj_fullM``) of ``model`` at angles ``q``."""
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, inertia)
    return inertia


def inner_steps(
    dt: float,
    inertia: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    margin: float = STIFF_STEP_MARGIN,
) -> int:
    """Inner control steps per period ``dt`` that keep the held impedance law stable.

    The smallest n with ``(dt / n) sqrt(max eig(M^-1 K)) <= margin`` and
    ``(dt / n) max eig(M^-1 K_D) <= margin``: a spring or damper whose force
    is held over a step h is stable for ``h omega < 2`` and
    ``h eig(M^-1 K_D) < 2`` (forward Euler), ``margin`` 1 keeps half of it.
    """
    omega = np.sqrt(np.max(np.linalg.eigvals(np.linalg.solve(inertia, np.diag(kp))).real))
    rate = np.max(np.linalg.eigvals(np.linalg.solve(inertia, np.diag(kd))).real)
    return max(1, math.ceil(dt * max(omega, rate) / margin))


class StiffPlant(MujocoPlant):
    """The dynamic plant with stiff joints, its law evaluated at an inner rate.

    :class:`MujocoPlant`'s impedance law with inverse-dynamics feedforward and the same
    first-order hold of the command, but with joint stiffness ``kp`` (default
    :data:`STIFF_KP` on every joint) and the damping of ratio
    ``damping_ratio`` (:func:`damped_gains`), and the torque recomputed
    ``n`` times per control period (:func:`inner_steps` at q0; one physics
    step each), as the LWR4+'s own joint controllers run faster than the
    1 kHz command stream: 5000 Nm/rad on joint 7 (1e-3 kg m^2) is a
    2240 rad/s mode, unstable under a 1 ms torque hold.

    Within the period the command is fed as ``n`` sub-commands on the line
    from the previous command to ``qdot_cmd``, so the reference velocity
    follows the very ramp of the 1 kHz hold and q_ref its exact integral;
    ``[disturbance]`` is sampled at every inner step, ``[model_error]``
    acts as on the dynamic plant.  ``saturated`` says whether any inner
    step clipped a torque.  With the Table I gains instead of the stiff
    ones, this plant reproduces the dynamic plant's RCM maxima to 0.5 %
    (``tests/integration/test_floor.py``): what changes the result is the gains, not
    the rate.
    """

    name = "stiff"

    def __init__(
        self,
        problem: Problem,
        stiffness: float = STIFF_KP,
        damping_ratio: float = STIFF_DAMPING_RATIO,
        kp: np.ndarray | None = None,
        kd: np.ndarray | None = None,
    ) -> None:
        model = build_model(problem.robot_file, min(problem.dt, 1e-3))
        inertia = joint_inertia(model, problem.q0)
        if kp is None or kd is None:
            kp, kd = damped_gains(inertia, stiffness, damping_ratio)
        kp, kd = joint_gains(kp, inertia.shape[0], "kp"), joint_gains(kd, inertia.shape[0], "kd")
        n = inner_steps(problem.dt, inertia, kp, kd)
        inner = replace(problem, dt=problem.dt / n)
        super().__init__(inner, kp=kp, kd=kd, physics_dt=inner.dt)
        self.period, self.inner_steps = problem.dt, n
        self._start, self._sub = np.zeros(problem.q0.size), np.zeros(problem.q0.size)

    def apply(self, qdot_cmd: np.ndarray) -> None:
        n, start, sub = self.inner_steps, self._start, self._sub
        start[:] = self.qd_ref  # the previous command, exactly
        saturated = False
        for i in range(1, n):
            np.subtract(qdot_cmd, start, out=sub)
            sub *= i / n
            sub += start
            super().apply(sub)
            saturated = saturated or self.saturated
        super().apply(qdot_cmd)
        self.saturated = saturated or self.saturated
