"""What every trajectory is: :class:`Trajectory` and the :class:`Context` it is loaded in."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from qpbench.model.schema import Key


#: A load-time check of a sampled tip motion: ``(times, velocities, accelerations, where)``, raises
#: ScenarioError.
LimitCheck = Callable[[np.ndarray, np.ndarray, np.ndarray, str], None]


@dataclass(frozen=True)
class Context:
    """What building a trajectory from a scenario may need.

    ``start_tip``: the tip position at q0 (m); ``source``: the scenario file
    (named in errors); ``check_limits``: the robot's check of a sampled tip
    motion against its joint limits (:func:`qpbench.model.loading.tip_motion_check`).
    """

    start_tip: np.ndarray
    source: Path
    check_limits: LimitCheck | None = None

    def where(self, key: str) -> str:
        """``file: [trajectory] key``, the prefix of an error about ``key``."""
        return f"{self.source}: [trajectory] {key}"


@dataclass(frozen=True)
class Trajectory:
    """Base class: X_d(t) = the CasADi :meth:`expression` of t and :meth:`parameters`."""

    center: np.ndarray
    #: The ``[trajectory] type`` of this class.
    kind: ClassVar[str] = ""
    #: Scenario keys of this type (besides ``type``), validated with
    #: :func:`qpbench.model.schema.check_value`.
    keys: ClassVar[dict[str, Key]] = {}

    def parameters(self) -> np.ndarray:  # pragma: no cover - abstract
        """The numbers of the trajectory, as fed to :meth:`expression`."""
        raise NotImplementedError

    def structure(self) -> tuple:
        """What :meth:`expression` depends on besides the parameters.

        Equal structures share a graph.
        """
        return (self.kind, self.parameters().size)

    @staticmethod
    def expression(
        t: ca.SX, p: ca.SX, structure: tuple
    ) -> tuple[ca.SX, ca.SX]:  # pragma: no cover - abstract
        """X_d(t) and dX_d/dt (3 each) of the parameters ``p``.

        For a trajectory of ``structure``.
        """
        raise NotImplementedError

    @classmethod
    def from_spec(
        cls, spec: dict[str, Any], context: Context
    ) -> "Trajectory":  # pragma: no cover - abstract
        """The trajectory of a validated ``[trajectory]`` table."""
        raise NotImplementedError

    def shifted(self, offset: np.ndarray) -> "Trajectory":
        """The same trajectory moved by ``offset`` (m)."""
        return replace(self, center=np.asarray(self.center, float) + offset)

    @cached_property
    def function(self) -> ca.Function:
        """``(t, p) -> (X_d, dX_d/dt)``, the expression as a CasADi function."""
        t, p = ca.SX.sym("t"), ca.SX.sym("p", self.parameters().size)
        return ca.Function(
            f"trajectory_{self.kind}", [t, p], list(self.expression(t, p, self.structure()))
        )

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(X_d(t), dX_d/dt(t))`` in metres and metres per second."""
        X, V = self.function(t, self.parameters())
        return np.array(X).ravel(), np.array(V).ravel()

    def derivatives(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dX_d/dt and d2X_d/dt2 (n x 3 each) at ``times``.

        The expression and its derivative in t.
        """
        t, p = ca.SX.sym("t"), ca.SX.sym("p", self.parameters().size)
        _, V = self.expression(t, p, self.structure())
        motion = ca.Function("motion", [t, p], [V, ca.jacobian(V, t)]).map(len(times))
        V, A = motion(np.reshape(times, (1, -1)), self.parameters())
        return np.array(V).T, np.array(A).T

    def sample(self, times: np.ndarray) -> np.ndarray:
        """X_d at every entry of ``times`` (n x 3), the same numbers as :meth:`__call__`."""
        times = np.asarray(times, dtype=float)
        if times.size == 0:
            return np.zeros((0, 3))
        X, _ = self.function.map(times.size)(times.reshape(1, -1), self.parameters())
        return np.array(X).T
