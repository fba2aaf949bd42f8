"""The plants by name: what ``qpbench.run(plant=...)`` and ``--plant`` accept."""

from __future__ import annotations

from collections.abc import Callable

from qpbench.model.problem import Problem
from qpbench.sim.plant import KinematicPlant, MujocoPlant, Plant
from qpbench.sim.stiff_plant import StiffPlant


#: Plant names accepted by :func:`make_plant` and ``qpbench.run(plant=...)``.
PLANTS: dict[str, Callable[[Problem], Plant]] = {
    "dynamic": MujocoPlant,
    "kinematic": KinematicPlant,
    "stiff": StiffPlant,
}


def check_plant_name(name: str) -> str:
    """``name`` if it is one of :data:`PLANTS`, else a ``ValueError`` listing them."""
    if name not in PLANTS:
        raise ValueError(f"unknown plant {name!r}; choose one of {', '.join(PLANTS)}")
    return name


def make_plant(name: str, problem: Problem) -> Plant:
    """The plant ``name`` (``"dynamic"``, ``"kinematic"`` or ``"stiff"``) for ``problem``."""
    return PLANTS[check_plant_name(name)](problem)
