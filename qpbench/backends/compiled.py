"""What the backends of a compiled tick share (``daqp-compiled``, ``daqp-hqp-compiled``).

A :class:`CompiledBackend` is *fused* (:attr:`qpbench.backends.base.Backend.fused`):
the harness calls :meth:`CompiledBackend.tick` with the state, and one C call
(:class:`qpbench.backends.c_controller.CController`) evaluates the generated QP
function of the tick's problem, solves it and classifies the answer.
Without a C compiler (or the DAQP the tick links) it warns once and runs
its :attr:`~CompiledBackend.fallback` backend's Python path instead: the
same answers, slower.  A subclass says which tick (``flavour``), which
problem it is built for (:meth:`tick_problem`) and how a tick's record
becomes a :class:`~qpbench.backends.base.StepResult` (:meth:`_solved`,
:meth:`_classified`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from qpbench.backends import c_controller
from qpbench.backends import compiled_tick as ct
from qpbench.backends import c_sources
from qpbench.backends.base import Backend, StepResult, failed
from qpbench.backends.registry import backend as make_backend
from qpbench.backends.presets import default_accuracy, merged_options

if TYPE_CHECKING:
    from qpbench.model.instance import Instance
    from qpbench.model.problem import Problem


class CompiledBackend(Backend):
    """A compiled tick of :attr:`flavour` behind the backend interface, with a Python fallback."""

    kind: ClassVar[str] = "compiled"
    solver: ClassVar[str] = "daqp"
    fused: ClassVar[bool] = True
    default_accuracy = default_accuracy("daqp")
    defaults: ClassVar[dict[str, Any]] = {"options": None}
    #: The compiled tick (:data:`qpbench.backends.c_sources.QP_TICK` or ``HIERARCHY_TICK``).
    flavour: ClassVar[c_sources.Flavour] = c_sources.QP_TICK
    #: The backend whose Python path runs where the tick cannot be compiled.
    fallback: ClassVar[str] = ""
    #: The backend's own DAQP settings under the preset's and the user's (:func:`merged_options`).
    tuned: ClassVar[Mapping[str, Any]] = MappingProxyType({})

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        self.options = merged_options(
            self.name, self.solver, preset, self.settings["options"], self.tuned
        )
        unknown = sorted(set(self.options) - set(self.flavour.settable))
        if unknown:
            raise ValueError(
                f"backend {self.name!r}: DAQP settings {unknown} are not in the "
                f"{self.flavour.name} tick's DAQP; known: {', '.join(self.flavour.settable)}"
            )
        self._tick: c_controller.CController | None = None
        self._built_for: Any = None  # the problem's QP evaluator the tick was built for
        self._source: Problem | None = None
        self._target: Problem | None = None
        self._fallback: Backend | None = None
        self._data: Instance | None = None  # views of the tick's QP data (:meth:`reset`)

    def tick_problem(self, problem: "Problem") -> "Problem":
        """The problem whose QP function the tick evaluates (``problem`` itself by default)."""
        return problem

    def fallback_settings(self) -> dict[str, Any]:
        """The settings of the :attr:`fallback` backend: the same DAQP options."""
        return {"options": dict(self.options)}

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Build (or reuse) the compiled tick of ``problem``.

        Set its constants, drop the warm start.
        """
        super().reset(problem, q)
        target = self._target
        if self._source is not problem or target is None:  # target is None only before _source
            target = self.tick_problem(problem)
            self._source, self._target = problem, target
        if self._built_for is not target.evaluator:
            self._tick, self._built_for = (
                c_controller.load_tick(target, self.flavour),
                target.evaluator,
            )
            if self._tick is not None:
                self._tick.set("accuracy", self.accuracy)
                for key, value in self.options.items():
                    self._tick.set(key, value)
        if self._tick is None:
            self._fallback = make_backend(
                self.fallback, preset=self.preset, **self.fallback_settings()
            )
            self._fallback.reset(target, q)
        else:
            self._fallback = None
            self._tick.set_params(target.params)
        self._data = None if self._tick is None else self._tick.instance()  # views of its QP data

    @property
    def compiled(self) -> bool:
        """Whether the ticks run in C (False: the Python fallback)."""
        return self._tick is not None

    def tick(
        self,
        problem: "Problem",
        q: np.ndarray,
        t: float,
        dt: float,
        qdot_prev: np.ndarray | None = None,
    ) -> tuple[StepResult, float | None]:
        """One control tick from the state (the fused hook of the harness): the step and mu.

        ``qdot_prev`` is the previous command (None: zeros, as for
        ``problem.instance``).  mu is None where no instance could be built.
        A failure is a failed step, never an exception.  :attr:`last_instance` is a view of
        the tick's own QP data (the Python path's instance with the fallback).
        """
        tick = self._tick
        target = (
            self._target
            if problem is self._source and self._target is not None
            else self.tick_problem(problem)
        )
        self.last_instance = self._data
        if tick is None:
            return self._python_tick(target, q, t, dt, qdot_prev)
        if getattr(q, "shape", None) != tick.shape and np.shape(q) != tick.shape:
            self.last_instance = None
            return failed(
                f"instance: ValueError: q must be {tick.nq} finite joint angles, got {q!r}",
                nq=tick.nq,
            ), None
        if tick.tick(q, t, qdot_prev) == ct.SOLVED:
            return self._solved()
        return self._not_solved(target, q, t, qdot_prev)

    def _python_tick(
        self, problem: "Problem", q: np.ndarray, t: float, dt: float, qdot_prev: np.ndarray | None
    ) -> tuple[StepResult, float | None]:
        """The harness's own path (``problem.instance`` and ``step``) with the fallback backend."""
        try:
            inst = problem.instance(q, t, qdot_prev)
        except Exception as exc:  # noqa: BLE001 - a singular or invalid state is data
            return failed(f"instance: {type(exc).__name__}: {exc}", nq=np.size(q)), None
        assert self._fallback is not None  # reset() makes it wherever the tick is None
        self.last_instance = inst
        return self._fallback.step(inst, dt), inst.mu

    def _not_solved(
        self, problem: "Problem", q: np.ndarray, t: float, qdot_prev: np.ndarray | None
    ) -> tuple[StepResult, float | None]:
        """A tick that is not solved.

        Worded by the Python path that would have reached the same verdict.
        """
        tick = self._tick
        assert tick is not None  # called after a compiled tick
        info = tick.info()
        if info.reason in (ct.BAD_INPUT, ct.SINGULAR):  # Problem.instance raises: let it say why
            self.last_instance = None
            try:
                problem.instance(q, t, qdot_prev)
            except Exception as exc:  # noqa: BLE001
                return failed(f"instance: {type(exc).__name__}: {exc}", nq=tick.nq), None
            return failed(
                f"instance: the state is invalid (compiled tick reason {info.reason})",
                nq=tick.nq,
            ), None
        return self._classified(info), info.mu

    def _solved(self) -> tuple[StepResult, float]:  # pragma: no cover - abstract
        """The StepResult of a solved tick, read from the controller's buffers, and mu."""
        raise NotImplementedError

    def _classified(self, info: ct.TickInfo) -> StepResult:  # pragma: no cover - abstract
        """The StepResult of a tick the C code classified as inaccurate or failed.

        Worded as the Python path words it.
        """
        raise NotImplementedError

    def _compiled_solve(self, inst: "Instance") -> StepResult:
        """The C solve of an instance of the tick's own problem (:meth:`solve` checks it first)."""
        tick = self._tick
        assert tick is not None  # solve() calls it only with a compiled tick
        status = tick.solve(inst.qp_data(), certified=inst.certified())
        return self._solved()[0] if status == ct.SOLVED else self._classified(tick.info())
