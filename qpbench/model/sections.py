"""The scenario file's sections as typed values.

What the plant, the seeded starts and the safety verdict read.

A :class:`~qpbench.model.problem.Problem` keeps its scenario file's sections
as validated (``Problem.file_sections``, :func:`qpbench.model.scenario.read_scenario`,
with the defaults of :data:`qpbench.model.scenario.SCHEMA` filled in) and
derives :class:`Sections` from them once, when it is made: every consumer
reads one typed field (``problem.sections.controller.physics_dt``) instead
of a key of a dict, and a problem made with other file sections
(``dataclasses.replace``) gets its own.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from qpbench.model.effects import DYNAMIC_ONLY, MUJOCO_PLANTS, Disturbance, ModelError, Sensor
from qpbench.model.scenario import DEFAULT_TROCAR_RADIUS, DEFAULT_VFI_CENTERING, DEFAULT_VFI_ETA


@dataclass(frozen=True)
class ControllerSection:
    """``[controller]``: the joint impedance of the MuJoCo plant and its step (s).

    The impedance in Nm/rad, Nm s/rad, per joint.
    """

    kp: tuple[float, ...] | None = None
    kd: tuple[float, ...] | None = None
    physics_dt: float = 0.0005


@dataclass(frozen=True)
class SafetySection:
    """``[safety]``: the thresholds of the verdict (``docs/harness.md``, *Safety keys*)."""

    rcm_mm: float = 1.0
    tip_mm: float = 5.0
    measured_limit_pct: float = 1.0


@dataclass(frozen=True)
class TrocarSection:
    """``[trocar]``: formulation ``vfi``'s RCM tolerance ``radius`` r (m), its gain ``eta`` (1/s)
    and the weight ``centering`` w_c of its pull to the trocar point (0: none).

    (The trocar point itself, ``insertion`` or ``point``, is ``Problem.rcm``.)
    """

    radius: float = DEFAULT_TROCAR_RADIUS
    eta: float = DEFAULT_VFI_ETA
    centering: float = DEFAULT_VFI_CENTERING


@dataclass(frozen=True)
class InitialSection:
    """``[initial]``: what a run's seed draws.

    See :mod:`qpbench.model.initial`, ``docs/scenarios.md``.
    """

    tip_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rcm_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    random_q0: bool = False
    random_q0_spread: float = 0.05
    random_pose: bool = False
    self_motion_spread: float = 0.5
    insertion_min: float | None = None
    insertion_max: float | None = None
    limit_margin: float = 0.05
    random_tip_offset: float = 0.0
    random_rcm_offset: float = 0.0

    def given(self, *names: str) -> bool:
        """Whether any of the keys ``names`` is set in the file (not None)."""
        return any(getattr(self, name) is not None for name in names)


@dataclass(frozen=True)
class SensorSection:
    """``[sensor]``: encoder noise (rad) and quantization (rad), and the noise stream's seed."""

    noise_std: float = 0.0
    quantization: float = 0.0
    seed: int = 0

    def sensor(self) -> Sensor:
        """A fresh :class:`~qpbench.model.effects.Sensor` of this section (its noise restarted)."""
        return Sensor(self.noise_std, self.quantization, self.seed)


@dataclass(frozen=True)
class Sections:
    """The sections of a scenario file that a run reads, typed.

    ``disturbance``, ``sensor`` and ``model_error`` are None where the file
    has no such section (the plant effects of :mod:`qpbench.model.effects`).
    """

    description: str
    q0: tuple[float, ...]
    controller: ControllerSection
    safety: SafetySection
    initial: InitialSection
    trocar: TrocarSection = TrocarSection()
    disturbance: Disturbance | None = None
    sensor: SensorSection | None = None
    model_error: ModelError | None = None

    @classmethod
    def of(cls, file_sections: Mapping[str, Mapping[str, Any]]) -> "Sections":
        """The typed sections of a validated scenario file (lists as tuples)."""
        top = file_sections.get("", {})
        return cls(
            description=str(top.get("description", "")),
            q0=tuple(top.get("q0", ())),
            controller=_typed(ControllerSection, file_sections.get("controller", {})),
            safety=_typed(SafetySection, file_sections.get("safety", {})),
            initial=_typed(InitialSection, file_sections.get("initial", {})),
            trocar=_typed(TrocarSection, file_sections.get("trocar", {})),
            disturbance=Disturbance.from_settings(dict(file_sections.get("disturbance", {}))),
            sensor=_typed(SensorSection, file_sections["sensor"])
            if file_sections.get("sensor")
            else None,
            model_error=ModelError.from_settings(dict(file_sections.get("model_error", {}))),
        )

    def dynamic_only(self) -> list[str]:
        """The sections present that only a MuJoCo plant can simulate.

        See :data:`~qpbench.model.effects.DYNAMIC_ONLY`.
        """
        return [name for name in DYNAMIC_ONLY if getattr(self, name) is not None]


def check_plant(sections: Sections, plant: str, source: str) -> None:
    """Refuse ``[disturbance]`` or ``[model_error]`` on a plant that is not MuJoCo's.

    Its plants: :data:`~qpbench.model.effects.MUJOCO_PLANTS`.

    Raises ``ValueError`` naming the file, the section's first key set and the plant.
    """
    if plant in MUJOCO_PLANTS:
        return
    for name in sections.dynamic_only():
        value = getattr(sections, name)
        key = next(
            (f.name for f in fields(value) if getattr(value, f.name) != f.default),
            fields(value)[0].name,
        )
        raise ValueError(
            f"{source}: [{name}] {key}: only the dynamic and stiff (MuJoCo) plants simulate it, "
            f"not the {plant} plant; run with --plant dynamic or remove the section"
        )


def _typed(kind: type, spec: Mapping[str, Any]) -> Any:
    """``kind(**spec)`` for the keys ``kind`` has, lists as tuples."""
    names = {f.name for f in fields(kind)}
    return kind(
        **{k: tuple(v) if isinstance(v, list) else v for k, v in spec.items() if k in names}
    )


def without(
    file_sections: Mapping[str, Mapping[str, Any]], names: tuple[str, ...]
) -> dict[str, Any]:
    """The file sections without the sections ``names`` (a robot that tracks perfectly, say)."""
    return {k: v for k, v in file_sections.items() if k not in names}
