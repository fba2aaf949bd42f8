"""The dynamics of a neural network solver: gains, activation, integration, monitoring.

* the gain schedules gamma(t) of (27) (:class:`Gain`) and the saturation
  activation (28) with the exact flow of (27) (:func:`saturation_flow`);
* the integration of one control period, fixed-step forward Euler or a
  scipy ``solve_ivp`` method (:func:`integrate`);
* divergence detection (:func:`divergence`), convergence time
  (:class:`Convergence`) and the joint-box check (:func:`box_outside`).

:class:`qpbench.backends.neural.NeuralBackend` runs them tick by tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.integrate import solve_ivp

GAINS = ("exp", "capped", "power", "constant")
IVP_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
IMPLICIT_METHODS = ("Radau", "BDF", "LSODA")
PROJECTIONS = ("off", "output", "state")
INITS = ("zeros", "random")
#: Most forward-Euler substeps of one control period that ``substeps = "auto"`` may ask (nominal:
#: ~100).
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
            raise ValueError(
                f"setting cap={self.cap!r}: must be a finite number >= 1 (gamma = beta min(e^t, "
                "cap))"
            )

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
