"""What the neural-dynamics backends share: gains, activation, integration, monitoring.

The two networks of ``docs/backends.md`` (section "Neural dynamics") -- the paper's VPRNN
(``solvers/vprnn.py``, (26)-(29)) and the primal-dual projection RNN of Jin et al. 2017
(``solvers/rnn.py``) -- differ only in their right-hand side.  Everything else lives
here, once:

* the gain schedules gamma(t) of (27) (:class:`Gain`) and the saturation
  activation (28) with the exact flow of (27) (:func:`saturation_flow`);
* the integration of one control period, fixed-step forward Euler or a
  scipy ``solve_ivp`` method (:func:`integrate`);
* divergence detection (:func:`divergence`), convergence time
  (:class:`Convergence`) and the joint-box projection;
* :class:`NeuralBackend`, the per-tick loop (state kept across ticks, status,
  ``StepResult.info``) that both backends subclass.

The neural clock ``t`` of the gain is the time since :meth:`NeuralBackend.reset`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, ClassVar

import numpy as np
from scipy.integrate import solve_ivp

from qpbench.backends.base import Backend, Status, StepResult, failed
from qpbench.backends.solution import check_instance
from qpbench.common.timing import Timer

if TYPE_CHECKING:
    from qpbench.model.instance import Instance
    from qpbench.model.problem import Problem

GAINS = ("exp", "capped", "power", "constant")
IVP_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
IMPLICIT_METHODS = ("Radau", "BDF", "LSODA")
PROJECTIONS = ("off", "output", "state")
INITS = ("zeros", "random")
#: Most forward-Euler substeps of one control period that ``substeps = "auto"`` may ask (nominal: ~100).
MAX_SUBSTEPS = 100_000

Rhs = Callable[[float, np.ndarray], np.ndarray]


def check_choice(setting: str, value: Any, choices: tuple[str, ...]) -> None:
    """Raise ``ValueError`` naming ``setting`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"setting {setting}={value!r}: choose one of {', '.join(choices)}")


def check_positive(setting: str, value: Any) -> None:
    """Raise ``ValueError`` naming ``setting`` unless ``value`` is a positive finite number."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"setting {setting}={value!r}: must be a positive finite number")


def _exp(t: float) -> float:
    return math.exp(t) if t < 700.0 else math.inf


@dataclass(frozen=True)
class Gain:
    """Gain schedule gamma(t) >= beta of the neural dynamics (27); t = time since reset.

    ``exp``
        beta exp(t), the paper's varying parameter (27); unbounded.
    ``capped``
        beta min(exp(t), cap): the paper's schedule up to t = ln(cap), then constant.
    ``power``
        beta (t^p + p), a polynomial varying parameter; unbounded.
    ``constant``
        beta: the fixed-gain zeroing network (and the gain of the RNN).
    """

    kind: str
    beta: float
    cap: float = 1.5
    power: float = 1.0

    def __post_init__(self) -> None:
        check_choice("gain", self.kind, GAINS)
        check_positive("beta", self.beta)
        check_positive("power", self.power)
        if not (isinstance(self.cap, (int, float)) and 1.0 <= self.cap < math.inf):
            raise ValueError(f"setting cap={self.cap!r}: must be a finite number >= 1 (gamma = beta min(e^t, cap))")

    def __call__(self, t: float) -> float:
        """gamma(t), 1/s."""
        if self.kind == "exp":
            return self.beta * _exp(t)
        if self.kind == "capped":
            return self.beta * min(_exp(t), self.cap)
        if self.kind == "power":
            return self.beta * (t**self.power + self.power)
        return self.beta

    def sampled(self, t0: float, h: float, n: int) -> np.ndarray:
        """gamma at the ``n`` forward-Euler times t0, t0 + h, ... of :func:`integrate`.

        The times are summed one step at a time as :func:`integrate` sums them,
        so the gains are the very floats its right-hand side sees.
        """
        if self.kind == "constant":
            return np.full(n, self.beta)
        times = np.cumsum(np.concatenate([[t0], np.full(n - 1, h)]))  # sequential sums, as t += h
        return np.array([self(t) for t in times])

    def integral(self, t0: float, t1: float) -> float:
        """The integral of gamma over [t0, t1], in closed form (used by the exact flow)."""
        b = self.beta
        if self.kind == "exp":
            return b * _exp(t0) * math.expm1(t1 - t0) if t1 < 700.0 else math.inf
        if self.kind == "capped":
            tc = math.log(self.cap)
            lo, hi = min(t0, tc), min(t1, tc)
            return b * (math.exp(hi) - math.exp(lo)) + b * self.cap * (max(t1, tc) - max(t0, tc))
        if self.kind == "power":
            p = self.power
            return b * ((t1 ** (p + 1) - t0 ** (p + 1)) / (p + 1) + p * (t1 - t0))
        return b * (t1 - t0)


def saturate(delta: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The saturation activation phi of (28), elementwise, bounds ``lo < 0 < hi``."""
    return np.clip(delta, lo, hi)


def saturation_flow(delta: np.ndarray, G: float, lo: float, hi: float) -> np.ndarray:
    """Exact solution of d(delta)/dt = -gamma(t) phi(delta) (27)-(28) from ``delta``.

    (27) is elementwise, so each error decays on its own, depending on gamma
    only through ``G`` = the integral of gamma over the period: inside
    [lo, hi] delta exp(-G); above hi it first falls linearly, delta - hi G,
    until it reaches hi at G1 = delta/hi - 1, then hi exp(-(G - G1)); below lo
    symmetrically.
    """
    out = delta * math.exp(-G) if G < math.inf else np.zeros_like(delta)
    for bound, outside in ((hi, delta > hi), (lo, delta < lo)):
        if outside.any():
            d = delta[outside]
            G1 = d / bound - 1.0
            with np.errstate(over="ignore", invalid="ignore"):
                out[outside] = np.where(G <= G1, d - bound * G, bound * np.exp(G1 - G))
    return out


@dataclass
class Integration:
    """One control period integrated: the new state, integrator steps, RHS evaluations, error."""

    y: np.ndarray
    steps: int
    nfev: int
    error: str = ""


def integrate(
    rhs: Rhs,
    y0: np.ndarray,
    t0: float,
    dt: float,
    method: str,
    substeps: int,
    rtol: float,
    atol: float,
    jac: Rhs | None = None,
) -> Integration:
    """Integrate y' = rhs(t, y) over [t0, t0 + dt].

    ``method="euler"``: ``substeps`` forward-Euler steps of length dt/substeps
    (the discrete-time network).  Otherwise the adaptive scipy
    ``solve_ivp(method=...)`` with ``rtol``/``atol``; ``jac`` is passed to the
    implicit methods.
    """
    if method == "euler":
        h, y, t = dt / substeps, y0, t0
        for _ in range(substeps):
            y = y + h * rhs(t, y)
            t += h
        return Integration(y, substeps, substeps)
    extra = {"jac": jac} if jac is not None and method in IMPLICIT_METHODS else {}
    sol = solve_ivp(rhs, (t0, t0 + dt), y0, method=method, rtol=rtol, atol=atol, **extra)
    if sol.status != 0:
        return Integration(y0, len(sol.t) - 1, sol.nfev, f"{method} failed: {sol.message}")
    return Integration(sol.y[:, -1], len(sol.t) - 1, sol.nfev)


def divergence(y: np.ndarray, res_start: float, res_end: float, floor: float, growth: float) -> str:
    """Why the neural state diverged over one period, or ``""``.

    Diverged: a non-finite state, or a residual that grew by more than
    ``growth`` over the period while above ``floor``.  A converging network
    only shrinks its residual over a period (the Lyapunov argument (30)-(34)
    for the VPRNN), so growth is the discretization's instability, not data.
    """
    if not (math.isfinite(res_end) and np.all(np.isfinite(y))):
        return "non-finite neural state"
    if res_end > floor and res_end > growth * res_start:
        return f"residual grew from {res_start:.3g} to {res_end:.3g} in one period"
    return ""


class Convergence:
    """The time after which the residual stays below ``tol`` (None while it is above)."""

    __slots__ = ("tol", "at")

    def __init__(self, tol: float) -> None:
        self.tol = tol
        self.at: float | None = None

    def update(self, t: float, residual: float) -> None:
        """Record the residual at neural time ``t`` (end of a period)."""
        if residual > self.tol:
            self.at = None
        elif self.at is None:
            self.at = t


def box_outside(x: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> tuple[int, float]:
    """How many entries of ``x`` lie outside [lb, ub], and by how much at most."""
    excess = np.maximum(x - ub, lb - x)
    return int(np.count_nonzero(excess > 0.0)), float(max(excess.max(), 0.0))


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
        """Neural time (s since reset) after which the residual has stayed below :attr:`accuracy`."""
        return self._convergence.at

    def _initial_state(self, size: int) -> np.ndarray:
        if self.settings["init"] == "random":
            return self._rng.standard_normal(size)
        return np.zeros(size)

    # ------------------------------------------------------- subclass hooks
    def _advance(self, inst: "Instance", dt: float, y: np.ndarray) -> Integration:  # pragma: no cover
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

        ``auto`` refuses (``ValueError``, a failed step) a network so stiff that it would need more than
        :data:`MAX_SUBSTEPS` per period (e.g. formulation ``soft``'s tip weight 1e7 in W), instead of
        running for hours: an implicit integrator (``integrator = "Radau"``) is the way there.
        """
        if self.settings["substeps"] != "auto":
            return self.settings["substeps"]
        fastest = self.gain(self.t + dt) * self._rate(inst)  # every schedule is nondecreasing
        substeps = max(1, math.ceil(dt * fastest)) if math.isfinite(fastest) else 1
        if substeps > MAX_SUBSTEPS:
            raise ValueError(f"forward Euler would need {substeps:.3g} substeps per period for stability (gain x |W|_F "
                             f"= {fastest:.3g} /s), more than {MAX_SUBSTEPS}: use integrator = 'Radau'")
        return substeps

    def _integrate(self, inst: "Instance", dt: float, y: np.ndarray, rhs: Rhs, jac: Rhs) -> Integration:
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
        reason = divergence(run.y, self._res, res, self.settings["divergence_floor"], self.growth_limit)
        if reason:
            self._failure = f"neural state diverged: {reason} (t = {self.t:.4g} s, gamma = {self.gain(self.t):.3g})"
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
            qdot=x[: inst.nq].copy(), status=status, solve_time_us=0.0, iterations=period.steps, primal_residual=primal,
            dual_residual=float(np.abs(period.r[:n]).max()), reason=reason, x=x.copy(), info=info,
        )

    def _status(self, res: float, outside: int) -> tuple[Status, str]:
        if res > self.accuracy:
            return Status.INACCURATE, f"neural state not converged: residual {res:.3g} > {self.accuracy:g}"
        if outside and self.settings["projection"] == "off":
            return Status.INACCURATE, f"qdot outside the joint box at {outside} joints (projection off)"
        if outside:
            return Status.INACCURATE, f"qdot clipped to the joint box at {outside} joints"
        return Status.SOLVED, ""


@dataclass
class NetworkPeriod:
    """What one period of the network produced: output x, residual vector and norm, work, box violation."""

    x: np.ndarray
    r: np.ndarray
    res: float
    steps: int
    nfev: int
    outside: int
    excess: float
