"""``lex:NAME``: the strict-priority cascade RCM > tip > manipulability.

Each level solved by QP backend NAME.

The engine is :mod:`qpbench.backends.lexicographic` (the three level QPs and the
cascade, with the equations); this module makes a backend of it for any QP
backend NAME (``Backend.is_qp``): ``lex:daqp-native``, ``lex:qpsolvers:osqp``,
``lex:osqp`` (the alias's target, so the same backend).  Each level has its
own instance of NAME, so a persistent solver keeps one warm start per level.

Listed (``qpbench list``, ``compare --solvers all``): the cascade over each
native QP backend (:data:`LISTED`); every other ``lex:NAME`` is made on
demand by :func:`factory_for` (:mod:`qpbench.backends.registry`).  Refused with a
one-line error: a NAME that is not a QP backend (``nullspace``, ``vprnn``),
a fused one (``daqp-compiled`` solves only the instances of its compiled
tick of (22)), an unknown one.

Settings: ``eps`` (:data:`qpbench.backends.lexicographic.DEFAULT_EPS`), the
regularization of the levels; ``acceleration_bounds`` (True): the levels'
joint box gets the acceleration bounds of the problem's robot where the
formulation's box has none (:func:`qpbench.backends.lexicographic.task_box`);
and every setting of NAME (``options``, ``warm_start``, ...), passed to its
three instances with the preset.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from qpbench.backends.base import Backend, StepResult
from qpbench.backends.lexicographic import DEFAULT_EPS, LEVELS, cascade, task_box

if TYPE_CHECKING:
    from qpbench.model.instance import Instance
    from qpbench.model.problem import Problem
    from qpbench.backends.registry import Factory, Registry

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("lex:*",)
#: The listed cascades, of the native QP backends, and the libraries they need (read by
#: ``qpbench list`` without importing this module, qpbench.backends.catalog).
KIND = "lexicographic"
REQUIRES = {
    "lex:daqp-native": ("daqp",),
    "lex:osqp-native": ("osqp",),
    "lex:proxsuite-native": ("proxsuite",),
    "lex:clarabel-native": ("clarabel",),
}
#: The inner backends of the listed cascades.
LISTED = tuple(name.removeprefix("lex:") for name in REQUIRES)
#: The cascade's own settings (the others go to the inner backend).
OWN: dict[str, Any] = {"eps": DEFAULT_EPS, "acceleration_bounds": True}


class Lexicographic(Backend):
    """The cascade of :mod:`qpbench.backends.lexicographic`.

    One instance of the QP backend :attr:`inner` per level.
    """

    kind: ClassVar[str] = "lexicographic"
    #: Not a solver of (22): its answer is (22)'s only where both tasks are feasible
    #: (docs/backends.md).
    is_qp: ClassVar[bool] = False
    #: Its rows are priority levels, met as closely as the levels above allow: a solved step
    #: claims the box alone.
    claims_equalities: ClassVar[bool] = False
    #: The factory of the QP backend solving each level (a staticmethod, so that a function works
    #: too).
    inner: ClassVar[Any] = None
    inequality_refusal: ClassVar[str] = "the cascade's levels are the equality tasks of (20)"

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        eps = self.settings["eps"]
        if (
            isinstance(eps, bool)
            or not isinstance(eps, (int, float))
            or not (math.isfinite(eps) and eps > 0)
        ):
            raise ValueError(
                f"backend {self.name!r}: setting eps must be a positive number, got {eps!r}"
            )
        if not isinstance(self.settings["acceleration_bounds"], bool):
            raise ValueError(
                f"backend {self.name!r}: setting acceleration_bounds must be true or false, "
                f"got {self.settings['acceleration_bounds']!r}"
            )
        passed = {key: value for key, value in settings.items() if key not in OWN}
        self.levels = tuple(self.inner(preset=preset, **passed) for _ in LEVELS)

    def effective_settings(self) -> dict[str, Any]:
        """The cascade's own settings, and its levels' backend's under ``levels``."""
        return {**super().effective_settings(), "levels": self.levels[0].effective_settings()}

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Reset every level's backend (drops their warm starts)."""
        super().reset(problem, q)
        for level in self.levels:
            level.reset(problem, q)

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """The three levels in turn (:func:`qpbench.backends.lexicographic.cascade`)."""
        if self.problem is None:
            raise RuntimeError(
                f"{self.name}: reset(problem, q) before step (the weights h0, h1 are the problem's)"
            )
        box = task_box(inst, self.problem, self.settings["acceleration_bounds"])
        return cascade(
            inst, self.levels, self.problem.weights, float(self.settings["eps"]), dt, self.name, box
        )


def lex_class(inner_name: str, inner: "Factory") -> type[Lexicographic]:
    """The backend class ``lex:inner_name`` over the QP backend factory ``inner``.

    ``ValueError`` if it cannot be one.
    """
    name = f"lex:{inner_name}"
    if not getattr(inner, "is_qp", True):
        raise ValueError(
            f"backend {name!r}: {inner_name!r} is not a QP backend, so it cannot solve the "
            "cascade's levels"
        )
    if getattr(inner, "fused", False):
        raise ValueError(
            f"backend {name!r}: {inner_name!r} is a compiled tick of (22) and solves only (22)'s "
            "instances"
        )
    inner_defaults = getattr(inner, "defaults", {})
    clash = sorted(set(OWN) & set(inner_defaults))
    if clash:
        raise ValueError(
            f"backend {name!r}: {inner_name!r} has a setting {clash[0]!r} of the cascade's own"
        )
    attributes: dict[str, Any] = {
        "name": name,
        "inner": staticmethod(inner),
        "defaults": {**OWN, **inner_defaults},
        "default_accuracy": getattr(inner, "default_accuracy", Backend.default_accuracy),
        "__doc__": (
            f"RCM > tip > manipulability, each level solved by {inner_name!r} "
            "(qpbench.backends.lexicographic)."
        ),
    }
    return type(f"Lex_{inner_name}", (Lexicographic,), attributes)


def factory_for(name: str, registry: "Registry") -> type[Lexicographic]:
    """The backend ``lex:NAME`` for the QP backend NAME (or an alias of one) of ``registry``.

    Raises ``ValueError`` (one line, naming ``name``) where NAME is unknown,
    unavailable, not a QP backend or fused.
    """
    inner_name = name.removeprefix("lex:")
    try:
        target = registry.resolve(inner_name)
        inner = registry.factory(target)
    except ValueError as exc:
        raise ValueError(f"backend {name!r}: {exc}") from None
    return lex_class(target, inner)


#: Made by :func:`factory_for` once every module is imported (qpbench.backends.registry).
BACKENDS = {f"lex:{inner}": None for inner in LISTED}
