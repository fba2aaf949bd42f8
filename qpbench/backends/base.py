"""One interface for every backend: discrete QP solvers and neural dynamics.

A backend is created with its settings, ``reset`` for a problem and an
initial state, then ``step``-ped once per control tick::

    b = qpbench.backend("osqp", preset="high")
    b.reset(problem, q)
    s = b.step(inst, dt)      # StepResult: qdot, status, solve_time_us, ...

Backends live in ``solvers/``, one module per file (see :mod:`qpbench.backends.registry`).
A module defines one or more :class:`Backend` subclasses and lists them in
``BACKENDS``.  ``step`` never raises for a solver failure: it returns
``Status.FAILED`` with a reason and ``qdot = 0`` (hold), so long runs go on.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from qpbench.backends.catalog import KINDS, PRESETS
from qpbench.model.scenario import ACCELERATION_BOUNDED, TOLERANCE_FORMS

if TYPE_CHECKING:
    from qpbench.model.instance import Instance
    from qpbench.model.problem import Problem

__all__ = ["KINDS", "PRESETS", "Backend", "Status", "StepResult", "failed", "parse_settings"]


class Status(str, Enum):
    """Outcome of one step."""

    SOLVED = "solved"
    INACCURATE = "inaccurate"
    FAILED = "failed"


@dataclass
class StepResult:
    """What a backend returns for one control tick.

    Attributes
    ----------
    qdot : ndarray
        Joint velocity command (nq), rad/s; zeros when ``status`` is failed.
    status : Status
    solve_time_us : float
        Wall time of the backend's own work (``time.perf_counter_ns``), in µs.
    iterations : int
        Solver iterations or integrator steps; 0 where not defined.
    primal_residual, dual_residual, duality_gap : float or None
        qpsolvers' definitions, where the backend defines them.
    reason : str
        Why the step failed or is inaccurate; empty otherwise.
    x : ndarray or None
        The full primal vector (qdot, and psi where the formulation has it).
    info : dict
        Backend-specific extras (e.g. the KKT residual of a neural network).
    """

    qdot: np.ndarray
    status: Status
    solve_time_us: float
    iterations: int = 0
    primal_residual: float | None = None
    dual_residual: float | None = None
    duality_gap: float | None = None
    reason: str = ""
    x: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True unless the step failed."""
        return self.status is not Status.FAILED


def failed(reason: str, solve_time_us: float = 0.0, nq: int = 0) -> StepResult:
    """A failed step: hold (qdot = 0, ``nq`` zeros; :meth:`Backend.step` sizes it) and say why."""
    return StepResult(
        qdot=np.zeros(nq), status=Status.FAILED, solve_time_us=solve_time_us, reason=reason
    )


class Backend:
    """Base class of every backend.

    Subclasses set ``name`` (and ``default_accuracy`` where the backend's
    own default is not 1e-6), take their settings as keyword arguments
    declared in ``defaults``, and implement :meth:`solve`.  :meth:`step`
    wraps :meth:`solve` so that an exception or a non-finite answer becomes
    a failed step.

    ``accuracy`` is the absolute tolerance on the residuals in force (the
    preset's, or ``default_accuracy`` for preset ``default``); ``tolerance``
    is the infinity-norm distance to a high-accuracy reference qdot that the
    tolerance tests allow, ``tolerance_factor * accuracy`` unless a subclass
    sets it.  Both are documented per backend in ``docs/backends.md``.
    """

    name: ClassVar[str] = ""
    #: Absolute accuracy of the residuals at preset ``default`` (the solver's own default).
    default_accuracy: ClassVar[float] = 1e-6
    #: qdot tolerance per unit of accuracy (conditioning of (22), see docs/backends.md).
    tolerance_factor: ClassVar[float] = 100.0
    #: Whether the backend solves a QP (so the instance benchmark applies).
    is_qp: ClassVar[bool] = True
    #: Its group in ``qpbench list`` (a key of :data:`KINDS`).
    kind: ClassVar[str] = "other"
    #: Settings and their defaults, for ``qpbench list`` and the docs.
    defaults: ClassVar[dict[str, Any]] = {}
    #: Whether :meth:`tick` builds the instance itself, in one call with the solve (a compiled tick,
    #: ``daqp-compiled``): it then solves only the instances of its own problem.
    fused: ClassVar[bool] = False
    #: Why the backend cannot honour an inequality row, ``vfi``'s RCM (a row with a slack
    #: ``s >= 0``, :data:`~qpbench.model.scenario.TOLERANCE_FORMS`): it then refuses those
    #: formulations at :meth:`reset`; empty where it solves the instance with all its bounds.
    inequality_refusal: ClassVar[str] = ""
    #: Why the backend cannot honour a box with the acceleration bounds (``soft`` and ``vfi`` by
    #: default, ``[limits] acceleration_bounds``): it then refuses such problems at :meth:`reset`;
    #: empty where it honours every bound.
    box_refusal: ClassVar[str] = ""
    #: Whether a solved step claims the instance's equalities ``A x = b`` as well as its box: False
    #: for a strict hierarchy or a baseline, whose rows are tasks met only as closely as the levels
    #: above allow (the harness then checks the box alone, :mod:`qpbench.sim.checks`).
    claims_equalities: ClassVar[bool] = True
    #: The instance the last :meth:`tick` solved, None where it built none: what the harness checks
    #: the step against (a view of the compiled tick's own QP data for a fused backend).
    last_instance: "Instance | None" = None

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
        unknown = set(settings) - set(self.defaults)
        if unknown:
            known = ", ".join(sorted(self.defaults)) or "none"
            raise ValueError(
                f"backend {self.name!r}: unknown settings {sorted(unknown)}; known: {known}"
            )
        self.preset = preset
        self.settings = {**self.defaults, **settings}
        self.problem: Problem | None = None

    @classmethod
    def refusal(cls, formulation: str, accelerations_bounded: bool | None = None) -> str:
        """Why the backend refuses ``formulation`` (one line), or ``""`` where it solves it.

        ``accelerations_bounded``: whether the box has the acceleration bounds (None: the
        formulation's default, ``ACCELERATION_BOUNDED``; ``Problem.accelerations_bounded``).
        """
        if cls.inequality_refusal and formulation in TOLERANCE_FORMS:
            return (
                f"backend {cls.name!r} does not solve formulation {formulation!r}: its RCM is an "
                f"inequality row and {cls.inequality_refusal}; use a QP backend"
            )
        if accelerations_bounded is None:
            accelerations_bounded = formulation in ACCELERATION_BOUNDED
        if cls.box_refusal and accelerations_bounded:
            return (
                f"backend {cls.name!r} does not solve formulation {formulation!r} with the "
                f"acceleration bounds: {cls.box_refusal}; use a QP backend, or "
                "[limits] acceleration_bounds = false"
            )
        return ""

    @property
    def accuracy(self) -> float:
        """Absolute tolerance on primal residual, dual residual and duality gap in force."""
        eps = PRESETS[self.preset]
        return self.default_accuracy if eps is None else eps

    @property
    def tolerance(self) -> float:
        """Infinity-norm tolerance on qdot against a high-accuracy reference (rad/s)."""
        return self.tolerance_factor * self.accuracy

    def effective_settings(self) -> dict[str, Any]:
        """The settings in force after the preset and ``--set``.

        ``preset``, ``accuracy``, every setting, and the solver options the backend passes
        (``options``, where it has them).  What ``report.html`` tabulates per backend; a
        backend that adds options of its own at setup extends it.
        """
        out = {"preset": self.preset, "accuracy": self.accuracy, **self.settings}
        options = getattr(self, "options", None)
        if isinstance(options, dict):
            out["options"] = dict(options)
        return out

    def check_problem(self, problem: "Problem") -> None:
        """Raise ``ValueError`` (:meth:`refusal`'s one line) if the backend refuses ``problem``."""
        refusal = self.refusal(problem.formulation, problem.accelerations_bounded)
        if refusal:
            raise ValueError(refusal)

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Prepare for a run of ``problem`` from joint angles ``q``; drop warm starts.

        Raises ``ValueError`` (one line, naming the backend and the formulation) for a
        formulation with an inequality row that the backend cannot honour
        (:attr:`inequality_refusal`), or a box with acceleration bounds (:attr:`box_refusal`).
        """
        self.check_problem(problem)
        self.problem = problem
        self.last_instance = None

    def solve(self, inst: "Instance", dt: float) -> StepResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def step(self, inst: "Instance", dt: float) -> StepResult:
        """One control tick: never raises, never returns NaN."""
        nq = inst.q_state.shape[0]
        try:
            result = self.solve(inst, dt)
        except Exception as exc:  # a solver failure is data, not a crash
            return failed(f"{type(exc).__name__}: {exc}", nq=nq)
        if result.ok and (
            result.qdot.shape != (nq,) or not math.isfinite(result.qdot.sum())
        ):  # NaN or inf in it
            return failed(
                f"{self.name}: non-finite or misshapen qdot {result.qdot!r}",
                result.solve_time_us,
                nq,
            )
        if not result.ok and result.qdot.shape != (nq,):
            result.qdot = np.zeros(nq)
        return result

    def tick(
        self,
        problem: "Problem",
        q: np.ndarray,
        t: float,
        dt: float,
        qdot_prev: np.ndarray | None = None,
    ) -> tuple[StepResult, float | None]:
        """One control tick from the state: the step and mu (None where no instance could be built).

        ``inst = problem.instance(q, t, qdot_prev); step(inst, dt)`` (``qdot_prev``
        None: zeros); a state the problem refuses (a singular configuration, a
        non-finite q) is a failed step, never an exception.  The instance is kept as
        :attr:`last_instance`.  A :attr:`fused` backend (a compiled tick) overrides it to do
        both in one call.
        """
        try:
            inst = problem.instance(q, t, qdot_prev)
        except Exception as exc:  # noqa: BLE001 - a singular or invalid state is data
            self.last_instance = None
            return failed(f"instance: {type(exc).__name__}: {exc}", nq=np.size(q)), None
        self.last_instance = inst
        return self.step(inst, dt), inst.mu

    def __repr__(self) -> str:
        return f"{type(self).__name__}(preset={self.preset!r}, {self.settings})"


_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


def parse_settings(assignments: Iterable[str]) -> dict[str, Any]:
    """Backend settings from ``KEY=VALUE`` texts (``qpbench run --set``): ``{KEY: VALUE}``.

    VALUE is read as a TOML value (``5``, ``1e-6``, ``true``, ``"text"``,
    ``[1, 2]``), else as JSON (``null``), else kept as the text itself
    (``weights=table1``).  A dotted KEY sets an entry of a dict setting:
    ``options.max_iter=50`` gives ``{"options": {"max_iter": 50}}``.
    Raises ``ValueError`` naming the assignment for a malformed one or a key
    given twice.
    """
    settings: dict[str, Any] = {}
    for text in assignments:
        key, sep, raw = text.partition("=")
        key = key.strip()
        if not sep or not _KEY.fullmatch(key):
            raise ValueError(
                f"--set {text!r}: expected KEY=VALUE, KEY a setting name (options.NAME for a "
                "solver option)"
            )
        *parents, leaf = key.split(".")
        target = settings
        for part in parents:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ValueError(f"--set {text!r}: {part!r} is already set to a value, not a table")
        if leaf in target:
            raise ValueError(f"--set {text!r}: {key} is given twice")
        target[leaf] = _value(raw.strip())
    return settings


def _value(raw: str) -> Any:
    """A TOML value, else a JSON value, else the text."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return json.loads(raw)
    except ValueError:
        return raw
