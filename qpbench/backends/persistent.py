"""QP backends that keep one solver object across control ticks."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from qpbench.backends.base import Backend, StepResult, failed
from qpbench.backends.solution import Residuals, SolverOutput, check_instance, step_result
from qpbench.common.timing import Timer
from qpbench.backends.presets import merged_options

if TYPE_CHECKING:
    from qpbench.model.instance import Instance
    from qpbench.model.problem import Problem


class PersistentBackend(Backend):
    """A QP backend keeping one solver object across control ticks.

    The object is created at the first step after :meth:`reset` (and again
    whenever the instance's shape or the set of finite bounds changes, or
    after a failed step), then updated in place each tick.  Subclasses set
    ``solver`` (the :data:`TOLERANCES` key) and implement :meth:`_setup`,
    :meth:`_update` and :meth:`_solve`; the solve time covers those three.
    ``StepResult.info["setup"]`` says whether the tick (re)built the object,
    ``info["internal_us"]`` is the solver's own timing (:class:`SolverOutput`).
    """

    solver: ClassVar[str] = ""
    kind: ClassVar[str] = "native"
    defaults: ClassVar[dict[str, Any]] = {"options": None}
    #: Whether a warm tick that fails is solved again from a new solver object within the tick
    #: (a stale working set may be refused or reported infeasible: DAQP's active set).
    cold_retry: ClassVar[bool] = False

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        self.options = merged_options(self.name, self.solver, preset, self.settings["options"])
        check_options(self.name, self.options, self.solver_settings())
        self._layout: tuple | None = None
        self._residuals = Residuals()

    @classmethod
    def solver_settings(cls) -> Any:
        """A fresh settings object of the solver, or a dict of its defaults.

        A settings object's attributes are the options.

        :func:`check_options` validates ``options`` against it when the
        backend is created, so that a misspelt option fails up front instead
        of failing every tick.
        """
        raise NotImplementedError

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Drop the solver object: the next step creates it."""
        super().reset(problem, q)
        self._layout = None

    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """Update (or create) the solver object, solve, and classify the answer.

        With :attr:`cold_retry`, a warm tick that fails (the update raises, or the answer is a
        failed step) is solved again from a new object within the tick (``info["retried"]``).
        """
        reason = check_instance(inst)
        if reason:
            return failed(f"{self.name}: {reason}")
        layout = inst.layout()
        fresh, self._layout = layout != self._layout, None  # None if this tick raises or fails
        result = self._attempt(inst, fresh)
        if self.cold_retry and not result.info.get("setup", True) and not result.ok:
            first_us = result.solve_time_us
            result = self._attempt(inst, True)
            result.solve_time_us += first_us
            result.info["retried"] = True
        if result.ok:
            self._layout = layout
        return result

    def _attempt(self, inst: "Instance", fresh: bool) -> StepResult:
        """One setup (``fresh``) or warm update, the solve and its classification.

        With :attr:`cold_retry`, a warm update that raises is a failed step with
        ``info["setup"]`` False, so that :meth:`solve` retries it; otherwise, and for a setup,
        the exception propagates (:meth:`Backend.step` makes it a failed step).
        """
        refused = ""
        with Timer() as timer:
            try:
                if fresh:
                    self._setup(inst)
                else:
                    fresh = self._update(inst)
            except RuntimeError as exc:
                if fresh or not self.cold_retry:
                    raise
                refused = f"{type(exc).__name__}: {exc}"
            out = None if refused else self._solve()
        if out is None:
            step = failed(refused, timer.us, inst.nq)
            step.info["setup"] = False
            return step
        info = {"setup": fresh, "internal_us": out.internal_us}
        return step_result(inst, out, self.accuracy, timer.us, self.name, info, self._residuals)

    def _setup(self, inst: "Instance") -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _update(self, inst: "Instance") -> bool:  # pragma: no cover - abstract
        """Load the new data into the solver object; True if it had to be rebuilt instead."""
        raise NotImplementedError

    def _solve(self) -> SolverOutput:  # pragma: no cover - abstract
        raise NotImplementedError


def option_names(settings: Any) -> list[str]:
    """The option names of a solver settings object or dict.

    An object's public non-callable attributes, a dict's keys.
    """
    if isinstance(settings, Mapping):
        return sorted(settings)
    return sorted(
        a for a in dir(settings) if not a.startswith("_") and not callable(getattr(settings, a))
    )


def check_options(backend: str, options: Mapping[str, Any], settings: Any) -> None:
    """Raise ``ValueError`` for an option that ``settings`` does not take.

    ``settings`` as :meth:`PersistentBackend.solver_settings` makes it.

    An unknown name is named with the known ones; a value is tried on the
    settings object (``setattr``, which the solvers' bindings type-check),
    or, for a dict of defaults, checked to be a number as its default is.
    """
    known = option_names(settings)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(
            f"backend {backend!r}: unknown solver option(s) {unknown}; known: {', '.join(known)}"
        )
    for key, value in options.items():
        if isinstance(settings, Mapping):
            default = settings[key]
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not number or (isinstance(default, int) and not isinstance(value, int)):
                raise ValueError(
                    f"backend {backend!r}: option {key}={value!r}: expected "
                    f"{type(default).__name__}"
                )
            continue
        expected = type(getattr(settings, key)).__name__
        try:
            setattr(settings, key, value)
        except (TypeError, ValueError, AttributeError, OverflowError):
            raise ValueError(
                f"backend {backend!r}: option {key}={value!r}: the solver takes a value of type "
                f"{expected}"
            ) from None
