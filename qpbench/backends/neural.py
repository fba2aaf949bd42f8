"""What the neural-dynamics backends share: the per-tick loop on :mod:`qpbench.backends.network`.

The two networks of ``docs/backends.md`` (section "Neural dynamics") -- the paper's VPRNN
(``solvers/vprnn.py``, (26)-(29)) and the primal-dual projection RNN of Jin et al. 2017
(``solvers/rnn.py``) -- differ only in their right-hand side.  Everything else lives once, in
:mod:`qpbench.backends.network` (gains, the saturation activation, the
integration of one period, divergence and convergence) and here:
:class:`NeuralBackend`, the per-tick loop (state kept across ticks, the
joint-box projection, status, ``StepResult.info``) that both backends subclass.

The neural clock ``t`` of the gain is the time since :meth:`NeuralBackend.reset`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from qpbench.backends.base import Backend, Status, StepResult, failed
from qpbench.backends.network import (
    INITS,
    IVP_METHODS,
    MAX_SUBSTEPS,
    PROJECTIONS,
    Convergence,
    Gain,
    Integration,
    Rhs,
    box_outside,
    check_choice,
    check_positive,
    divergence,
    integrate,
)
from qpbench.backends.solution import check_instance
from qpbench.common.timing import Timer

if TYPE_CHECKING:
    from qpbench.model.instance import Instance
    from qpbench.model.problem import Problem


class NeuralBackend(Backend):
    """A backend whose answer is the state of a neural network integrated in time.

    The state y = [x; lambda] (x = qdot, or [qdot; psi]) persists across
    ticks; each :meth:`step` integrates the network over the control period
    dt and returns ``qdot = y[:nq]`` (projected onto the joint box unless
    ``projection="off"``).  Subclasses define :meth:`_advance` (one period of
    their dynamics) and :meth:`_residual_vector` (the residual whose zero is
    their fixed point).

    Settings common to both networks (subclasses extend ``defaults``):

    ``gain``, ``beta``, ``cap``, ``power``
        gain schedule gamma(t), see :class:`Gain`.
    ``integrator``
        ``"euler"`` or a ``solve_ivp`` method (``"RK45"``, ``"LSODA"``, ...).
    ``substeps``
        forward-Euler steps per period, an int or ``"auto"`` (enough steps for
        h gamma rate <= 1, ``rate`` the fastest mode of the network).
    ``rtol``, ``atol``
        ``solve_ivp`` tolerances.
    ``projection``
        ``"off"``: qdot as the network gives it (violations counted);
        ``"output"``: qdot clipped to the box [lb, ub], state untouched;
        ``"state"``: the primal part of the state clipped as well.
    ``init``, ``seed``
        cold start: ``"zeros"``, or a seeded standard-normal state.
    ``divergence_floor``
        residual below which growth is not judged (rounding, and the O(dt^2)
        residual of a fixed-step network on a moving instance).

    The residual tolerance is :attr:`accuracy` (``default_accuracy``, or the
    preset's): below it a step is solved and the network counts as converged.
    """

    is_qp: ClassVar[bool] = False
    kind: ClassVar[str] = "neural"
    #: Residual tolerance (inf-norm) at preset ``default``.
    default_accuracy: ClassVar[float] = 1e-8
    #: Integrators this network accepts.
    integrators: ClassVar[tuple[str, ...]] = ("euler", *IVP_METHODS)
    #: Largest residual growth over one period that is not divergence.
    growth_limit: ClassVar[float] = 1.01
    defaults: ClassVar[dict[str, Any]] = {
        "gain": "constant",
        "beta": 1e3,
        "cap": 1.5,
        "power": 1.0,
        "integrator": "euler",
        "substeps": "auto",
        "rtol": 1e-6,
        "atol": 1e-9,
        "projection": "output",
        "init": "zeros",
        "seed": 0,
        "divergence_floor": 1e-3,
    }

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        s = self.settings
        self.gain = Gain(s["gain"], s["beta"], s["cap"], s["power"])
        check_choice("integrator", s["integrator"], self.integrators)
        check_choice("projection", s["projection"], PROJECTIONS)
        check_choice("init", s["init"], INITS)
        if s["substeps"] != "auto" and not (isinstance(s["substeps"], int) and s["substeps"] >= 1):
            raise ValueError(f"setting substeps={s['substeps']!r}: must be 'auto' or an int >= 1")
        for key in ("rtol", "atol", "divergence_floor"):
            check_positive(key, s[key])
        self._clear()

    # ----------------------------------------------------------------- state
    def _clear(self) -> None:
        self.y: np.ndarray | None = None
        self.t = 0.0
        self._res = math.inf
        self._failure = ""
        self._convergence = Convergence(self.accuracy)
        self._rng = np.random.default_rng(self.settings["seed"])

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Cold start: neural time 0, state zeros or seeded random (built at the first step)."""
        super().reset(problem, q)
        self._clear()

    @property
    def converged_at(self) -> float | None:
        """Neural time (s since reset) after which the residual stayed below :attr:`accuracy`."""
        return self._convergence.at

    def _initial_state(self, size: int) -> np.ndarray:
        if self.settings["init"] == "random":
            return self._rng.standard_normal(size)
        return np.zeros(size)

    # ------------------------------------------------------- subclass hooks
    def _advance(
        self, inst: "Instance", dt: float, y: np.ndarray
    ) -> Integration:  # pragma: no cover
        """Integrate the network over one period from ``y``."""
        raise NotImplementedError

    def _residual_vector(self, inst: "Instance", y: np.ndarray) -> np.ndarray:  # pragma: no cover
        """The residual whose zero is the network's fixed point (first n entries: primal block)."""
        raise NotImplementedError

    def _rate(self, inst: "Instance") -> float:
        """Bound on the network's fastest decay rate divided by gamma (for ``substeps="auto"``)."""
        return 1.0

    def _substeps(self, inst: "Instance", dt: float) -> int:
        """Forward-Euler substeps of one period: the setting, or enough for stability (``auto``).

        ``auto`` refuses (``ValueError``, a failed step) a network so stiff that it would need more
        than
        :data:`MAX_SUBSTEPS` per period (e.g. formulation ``soft``'s tip weight 1e7 in W), instead
        of
        running for hours: an implicit integrator (``integrator = "Radau"``) is the way there.
        """
        if self.settings["substeps"] != "auto":
            return self.settings["substeps"]
        fastest = self.gain(self.t + dt) * self._rate(inst)  # every schedule is nondecreasing
        substeps = max(1, math.ceil(dt * fastest)) if math.isfinite(fastest) else 1
        if substeps > MAX_SUBSTEPS:
            raise ValueError(
                f"forward Euler would need {substeps:.3g} substeps per period for stability (gain "
                f"x |W|_F = {fastest:.3g} /s), more than {MAX_SUBSTEPS}: use integrator = 'Radau'"
            )
        return substeps

    def _integrate(
        self, inst: "Instance", dt: float, y: np.ndarray, rhs: Rhs, jac: Rhs
    ) -> Integration:
        """One period of y' = rhs(t, y) with the configured integrator, from neural time ``t``."""
        s = self.settings
        substeps = self._substeps(inst, dt) if s["integrator"] == "euler" else 0
        return integrate(rhs, y, self.t, dt, s["integrator"], substeps, s["rtol"], s["atol"], jac)

    # -------------------------------------------------------------- the tick
    def solve(self, inst: "Instance", dt: float) -> StepResult:
        """Integrate the network over one control period and read qdot off its state.

        Validating ``inst`` and filling the StepResult are outside the timer
        (as for the QP backends); the network's own work -- W, the
        integration, the residual, the divergence check, the projection -- is
        inside it.
        """
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive period in seconds, got {dt!r}")
        if self._failure:
            return failed(self._failure)
        bad = check_instance(inst, convex=False)  # the networks need no convexity to run
        if bad:
            return failed(f"bad instance: {bad}")  # this tick only: the neural state is kept
        with Timer() as timer:
            period = self._period(inst, float(dt))
        result = failed(period) if isinstance(period, str) else self._result(inst, period)
        result.solve_time_us = timer.us
        return result

    def _period(self, inst: "Instance", dt: float) -> "NetworkPeriod | str":
        """Advance the state one period; the new state, or why the step failed."""
        size = inst.n + inst.A.shape[0]
        if self.y is None or self.y.shape != (size,):
            self.y = self._initial_state(size)
            self._res = float(np.abs(self._residual_vector(inst, self.y)).max())
        run = self._advance(inst, dt, self.y)
        if run.error:
            return run.error
        self.t += dt
        r = self._residual_vector(inst, run.y)
        res = float(np.abs(r).max())
        reason = divergence(
            run.y, self._res, res, self.settings["divergence_floor"], self.growth_limit
        )
        if reason:
            self._failure = (
                f"neural state diverged: {reason} (t = {self.t:.4g} s, gamma = "
                f"{self.gain(self.t):.3g})"
            )
            return self._failure
        y, n = run.y, inst.n
        nq = inst.nq  # joint velocities lead every state vector
        outside = box_outside(y[:nq], inst.lb[:nq], inst.ub[:nq])
        x = y[:n] if self.settings["projection"] == "off" else np.clip(y[:n], inst.lb, inst.ub)
        if self.settings["projection"] == "state" and outside[0]:
            y = np.concatenate([x, y[n:]])
            r = self._residual_vector(inst, y)
            res = float(np.abs(r).max())
        self.y, self._res = y, res
        self._convergence.update(self.t, res)
        return NetworkPeriod(x, r, res, run.steps, run.nfev, *outside)

    def _result(self, inst: "Instance", period: "NetworkPeriod") -> StepResult:
        """The StepResult of a tick: status, residuals, info."""
        x, n = period.x, inst.n
        status, reason = self._status(period.res, period.outside)
        primal = max(float(np.abs(inst.A @ x - inst.b).max()), box_outside(x, inst.lb, inst.ub)[1])
        info = {
            "kkt_residual": period.res,
            "inner_steps": period.steps,
            "nfev": period.nfev,
            "converged_at": self._convergence.at,
            "network_time": self.t,
            "gain": self.gain(self.t),
            "box_violation": period.outside,
            "box_excess": period.excess,
        }
        return StepResult(
            qdot=x[: inst.nq].copy(),
            status=status,
            solve_time_us=0.0,
            iterations=period.steps,
            primal_residual=primal,
            dual_residual=float(np.abs(period.r[:n]).max()),
            reason=reason,
            x=x.copy(),
            info=info,
        )

    def _status(self, res: float, outside: int) -> tuple[Status, str]:
        if res > self.accuracy:
            return (
                Status.INACCURATE,
                f"neural state not converged: residual {res:.3g} > {self.accuracy:g}",
            )
        if outside and self.settings["projection"] == "off":
            return (
                Status.INACCURATE,
                f"qdot outside the joint box at {outside} joints (projection off)",
            )
        if outside:
            return Status.INACCURATE, f"qdot clipped to the joint box at {outside} joints"
        return Status.SOLVED, ""


@dataclass
class NetworkPeriod:
    """What one period of the network produced.

    Output x, residual vector and norm, work, box violation.
    """

    x: np.ndarray
    r: np.ndarray
    res: float
    steps: int
    nfev: int
    outside: int
    excess: float
