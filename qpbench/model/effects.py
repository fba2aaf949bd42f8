"""Plant effects of a stress scenario.

An external force, encoder errors, a model the controller does not know.

Three optional scenario sections (``docs/scenarios.md``, *Plant effects*)
act on the plant only; the controller (problem (22) and its backend) is the
nominal one and never sees them:

``[disturbance]`` (:class:`Disturbance`)
    An external force on a body of the tool (tissue contact), applied by the
    MuJoCo plant through ``MjData.xfrc_applied`` at the body's centre of
    mass, evaluated once per control period at its start (t = k dt) and
    held over the period's physics steps, like the motor torques.
``[sensor]`` (:class:`Sensor`)
    Joint encoder noise and quantization on the q that the controller reads
    (:meth:`qpbench.sim.plant.Plant.measure`); the recorded q and every metric
    stay MuJoCo's true state.
``[model_error]`` (:class:`ModelError`)
    A heavier tool and joint friction in the simulated robot; the dynamic
    plant's inverse-dynamics feedforward keeps the nominal model.

:func:`check` validates what needs the robot (joint count, body names) when
a scenario is loaded; :func:`qpbench.model.sections.check_plant` refuses a
section the chosen plant cannot simulate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpbench.model.schema import ScenarioError

#: Body of ``[disturbance]`` (and of ``[model_error] tool_mass``) unless the scenario names another.
TIP_BODY = "tool_tip"
#: Sections that only the MuJoCo plants (``dynamic``, ``stiff``) can simulate.
DYNAMIC_ONLY = ("disturbance", "model_error")
#: The plants that simulate the dynamics (:data:`qpbench.sim.plants.PLANTS` but the kinematic one).
MUJOCO_PLANTS = ("dynamic", "stiff")
_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Disturbance:
    """External force (N, base frame) on ``body``: a step plus a sinusoid.

    ``F(t) = step_force [step_start <= t < step_end]
    + sine_amplitude sin(2 pi sine_frequency (t - sine_start)) [t >= sine_start]``:
    the sinusoid starts at zero force, so neither term has a jump other than
    the step's own.
    """

    body: str = TIP_BODY
    step_force: tuple[float, float, float] = _ZERO3
    step_start: float = 0.0
    step_end: float = math.inf
    sine_amplitude: tuple[float, float, float] = _ZERO3
    sine_frequency: float = 0.0
    sine_start: float = 0.0

    @classmethod
    def from_settings(cls, spec: dict[str, Any]) -> Disturbance | None:
        """The ``[disturbance]`` section; None if it is empty.

        Validated by :data:`qpbench.model.scenario.SCHEMA`.
        """
        if not spec:
            return None
        values: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in spec.items()
        }
        return cls(**values)

    def force(self, t: float) -> np.ndarray:
        """The force at time ``t`` (s), a new 3-vector (N, base frame)."""
        f = np.zeros(3)
        if self.step_start <= t < self.step_end:
            f += self.step_force
        if t >= self.sine_start and self.sine_frequency > 0.0:
            f += np.multiply(
                self.sine_amplitude,
                math.sin(2.0 * math.pi * self.sine_frequency * (t - self.sine_start)),
            )
        return f


class Sensor:
    """Joint encoders: Gaussian noise of ``noise_std`` rad per joint.

    Then rounding to ``quantization`` rad.

    ``q_meas = quantization * round((q + noise_std * n_k) / quantization)``
    with ``n_k`` standard normal, drawn per tick from
    ``numpy.random.default_rng(seed)`` (the section's ``seed`` alone, not the
    run's ``--seed``: the noise sequence is the same for every initial state),
    restarted by :meth:`reset`.  A zero ``noise_std`` or ``quantization``
    leaves that step out.
    """

    def __init__(self, noise_std: float = 0.0, quantization: float = 0.0, seed: int = 0) -> None:
        self.noise_std, self.quantization, self.seed = (
            float(noise_std),
            float(quantization),
            int(seed),
        )
        self.reset()

    @classmethod
    def from_settings(cls, spec: dict[str, Any]) -> Sensor | None:
        """The ``[sensor]`` section (validated); None if it is empty."""
        return cls(**spec) if spec else None

    def reset(self) -> None:
        """Restart the noise sequence (at the start of a run)."""
        self._rng = np.random.default_rng(self.seed)

    def measure(self, q: np.ndarray) -> np.ndarray:
        """The encoder reading of the true angles ``q`` (rad), a new array."""
        out = np.array(q, dtype=float)
        if self.noise_std > 0.0:
            out += self.noise_std * self._rng.standard_normal(out.shape)
        if self.quantization > 0.0:
            out = self.quantization * np.round(out / self.quantization)
        return out


@dataclass(frozen=True)
class ModelError:
    """How the simulated robot differs from the controller's model.

    ``tool_mass`` (kg) is added to the tip body (a point mass at its centre
    of mass); ``friction`` (Nm, MuJoCo joint ``frictionloss``: Coulomb
    friction) and ``damping`` (Nm s/rad, joint ``damping``: viscous) are one
    value per joint (a single number in the file is every joint's).
    """

    tool_mass: float = 0.0
    friction: tuple[float, ...] | float = 0.0
    damping: tuple[float, ...] | float = 0.0

    @classmethod
    def from_settings(cls, spec: dict[str, Any]) -> ModelError | None:
        """The ``[model_error]`` section (validated); None if it is empty."""
        if not spec:
            return None
        values: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in spec.items()
        }
        return cls(**values)

    def per_joint(self, name: str, nq: int) -> np.ndarray:
        """``friction`` or ``damping`` as ``nq`` values."""
        return np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (nq,)).copy()


def check(sections: dict[str, dict[str, Any]], nq: int, bodies: set[str], source: str) -> None:
    """Checks of the three sections that need the robot.

    Lengths per joint, body names, consistent times.

    Raises :class:`ScenarioError` naming ``source`` and the key.
    """
    dist = sections.get("disturbance", {})
    if dist:
        body = dist.get("body", TIP_BODY)
        if body not in bodies:
            raise ScenarioError(f"{source}: [disturbance] body: the robot has no body {body!r}")
        if "step_end" in dist and dist["step_end"] <= dist.get("step_start", 0.0):
            raise ScenarioError(
                f"{source}: [disturbance] step_end: must be after step_start, got "
                f"{dist['step_end']!r}"
            )
        if any(dist.get("sine_amplitude", _ZERO3)) and "sine_frequency" not in dist:
            raise ScenarioError(
                f"{source}: [disturbance] sine_frequency: required with a nonzero sine_amplitude"
            )
    for key in ("friction", "damping"):
        value = sections.get("model_error", {}).get(key)
        if isinstance(value, list) and len(value) != nq:
            raise ScenarioError(
                f"{source}: [model_error] {key}: expected one number or a list of {nq} "
                f"(one per joint), got {value!r}"
            )
    if TIP_BODY not in bodies and sections.get("model_error", {}).get("tool_mass"):
        raise ScenarioError(
            f"{source}: [model_error] tool_mass: the robot has no body {TIP_BODY!r}"
        )
