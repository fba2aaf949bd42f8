"""Backend ``rnn``: the primal-dual projection network of Jin, Li, La, Luo (IEEE TIE 2017).

"Manipulability optimization of redundant manipulators using dynamic neural
networks" solves the manipulability QP with a recurrent network on the state
y = [x; lambda] (x = [qdot; psi], or qdot for ``condensed``) with a
constant gain, projecting onto the merged joint box Omega.  On the
instance's problem (22) in qpsolvers' form -- min 1/2 x^T P x + q^T x,
A x = b, lb <= x <= ub, Lagrangian L = f - lambda^T (A x - b) -- it reads

    eps dx/dt      = -x + P_Omega(x - dL/dx),  dL/dx = P x + q - A^T lambda
    eps dlambda/dt = -dL/dlambda = b - A x

with eps = 1/gamma (gamma = beta = 1e3 by default, Table I).  With
lo = [lb; -inf], hi = [ub; +inf] and the KKT system (25) ``W y - l`` this is
one projection equation, gamma (-y + clip(y - (W y - l), lo, hi)), whose zero
is exactly a KKT point of (22) with its box.  Its fixed-point residual
``y - clip(y - (W y - l), lo, hi)`` (inf-norm) is the network's ``kkt_residual``;
it equals |W y - l| where no bound is active.

``rnn`` runs the network as the paper ran its RNN baseline (``weights="table1"``):
on problem (22) re-assembled with the RNN column of Table I, h0 = 0.01,
h1 = 0.01, h2 = 1, h4 = 1, k1 = 5, beta = 1e3 and lambda = 0.5, which this
module reads as Jin et al.'s joint-limit gain, the paper's alpha of the merged
box Omega (:data:`RNN_WEIGHTS`; ``docs/backends.md`` gives the reading and
why).  Table I gives the RNN no h3 and no k2: Jin et al. have no RCM task, and
the paper's RNN kept the trocar through the torque-level impedance (K_N, D_N)
that qpbench's joint-velocity loop does not have, so ``rnn`` keeps the RCM rows
of (22) with the scenario's h3 and k2.  The h0 = 0 baseline of ``mu_gain_pct``
keeps h0 = 0.  ``rnn-shared`` (``weights="instance"``) solves the instance as
given, the same problem every other backend solves.

Forward Euler (the default integrator), y <- y + h gamma (-y + P(y - (W y - l))),
runs in generated C (:class:`CompiledEuler`, :func:`euler_function`): about 100
substeps per 1 ms period would cost ~10 numpy calls each.  The other integrators
use the numpy right-hand side of :meth:`RNN._dynamics`.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import TYPE_CHECKING, Any, ClassVar

import casadi as ca
import numpy as np

from qpbench.backends import network, neural
from qpbench.model.codegen import compile_function

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

    from qpbench.model.problem import Problem

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("rnn", "rnn-shared")
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "neural"
REQUIRES = ()

#: Table I, RNN column: h0, h1, h2, h4, k1, and lambda = 0.5 as the box gain alpha (the module
#: docstring).
RNN_WEIGHTS = {"h0": 0.01, "h1": 0.01, "h2": 1.0, "h4": 1.0, "k1": 5.0, "alpha": 0.5}
WEIGHTS = ("instance", "table1")
#: Forward-Euler substeps per call of the compiled network (a period takes ceil(substeps / CHUNK)
#: calls).
CHUNK = 64


def euler_step(n: int, m: int) -> ca.Function:
    """One forward-Euler step of the network, y + h gamma (-y + P(y - (W y - l))).

    See the module docstring.

    ``(y, W, l, lb, ub, h, gamma) -> y_next`` on the KKT system (25) with ``n``
    primal and ``m`` dual unknowns: ``W`` row-major (``W.ravel()``), its
    lower-right m x m block, zero in (25), not read; the box [lb, ub] on the
    primal part, the multipliers unbounded (lo = [lb; -inf], hi = [ub; +inf]).
    The operations are those of the numpy right-hand side, in its order
    (C's fmin/fmax drop a NaN that ``np.clip`` keeps: they differ only on a
    non-finite state, which fails the divergence check either way).
    ``gamma = 0`` is no step (y unchanged): it pads a chunk.  Never inlined,
    so a chunk of steps compiles as calls of one C function.
    """
    size = n + m
    y, l, w = ca.SX.sym("y", size), ca.SX.sym("l", size), ca.SX.sym("W", size * size)
    lb, ub, h, gamma = ca.SX.sym("lb", n), ca.SX.sym("ub", n), ca.SX.sym("h"), ca.SX.sym("gamma")
    W, x, lam = ca.reshape(w, size, size).T, y[:n], y[n:]  # W row-major
    # W y = [[P, -A^T], [A, 0]] [x; lambda] by blocks
    Wy = ca.vertcat(ca.mtimes(W[:n, :n], x) + ca.mtimes(W[:n, n:], lam), ca.mtimes(W[n:, :n], x))
    u = y - (Wy - l)
    projected = ca.vertcat(ca.fmin(ca.fmax(u[:n], lb), ub), u[n:])
    y_next = ca.if_else(gamma > 0, y + h * (gamma * (projected - y)), y)
    return ca.Function(
        f"rnn_euler_step_{n}_{m}",
        [y, w, l, lb, ub, h, gamma],
        [y_next],
        ["y", "W", "l", "lb", "ub", "h", "gamma"],
        ["y_next"],
        {"never_inline": True},
    )


def euler_function(n: int, m: int, chunk: int) -> ca.Function:
    """``chunk`` steps of :func:`euler_step`.

    ``gamma`` a vector of one gain per step (0: no step).
    """
    step = euler_step(n, m)
    inputs = [*step.sx_in()[:6], ca.SX.sym("gamma", chunk)]
    y = inputs[0]
    for k in range(chunk):
        y = step(y, *inputs[1:6], inputs[6][k])
    return ca.Function(
        f"rnn_euler_{n}_{m}_{chunk}", inputs, [y], [*step.name_in()[:6], "gamma"], ["y_end"]
    )


class CompiledEuler:
    """Forward Euler of the network in generated C, ``chunk`` substeps per call.

    See :func:`euler_function`.

    ``compile=False`` evaluates the same graph in CasADi's SX virtual machine
    (``QPBENCH_NO_CODEGEN``, as for problem (22)).  The iterates are the numpy
    ``network.integrate(rhs, ..., method="euler")`` ones up to the rounding of
    the product W y.
    """

    def __init__(self, n: int, m: int, chunk: int = CHUNK, compile: bool = True) -> None:
        self.shape, self.chunk = (n, m), chunk
        self.function = compile_function(euler_function(n, m, chunk), compile=compile)

    def __call__(
        self,
        y: np.ndarray,
        W: np.ndarray,
        l: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        h: float,
        gamma: np.ndarray,
    ) -> np.ndarray:
        """The state after ``len(gamma)`` steps of length ``h`` from ``y``.

        Step k with gain ``gamma[k]``.
        """
        K = self.chunk
        padded = np.zeros(
            -(-gamma.size // K) * K
        )  # zero gains: the last call's steps past the period
        padded[: gamma.size] = gamma
        w = W.ravel()
        for start in range(0, padded.size, K):
            y = self.function(y, w, l, lb, ub, h, padded[start : start + K])
        return y.copy()


def table1_weights(weights: dict[str, float]) -> dict[str, float]:
    """``weights`` with Table I's RNN column (:data:`RNN_WEIGHTS`).

    h0 stays 0 where it is 0 (the mu-gain baseline).
    """
    return {**weights, **RNN_WEIGHTS, **({"h0": 0.0} if weights["h0"] == 0.0 else {})}


class RNN(neural.NeuralBackend):
    """Primal-dual projection network (Jin et al. 2017) on problem (22); see the module docstring.

    Settings (besides those of :class:`NeuralBackend`; gain ``constant``,
    beta = 1e3, forward Euler with enough substeps for stability):
    ``weights`` (``table1``, the default of ``rnn``: Table I's RNN column;
    ``instance``, the default of ``rnn-shared``: the instance as given).
    """

    name: ClassVar[str] = "rnn"
    #: The residual is not monotone along primal-dual trajectories: only a 10x jump is divergence.
    growth_limit: ClassVar[float] = 10.0
    defaults: ClassVar[dict[str, Any]] = {**neural.NeuralBackend.defaults, "weights": "table1"}

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        network.check_choice("weights", self.settings["weights"], WEIGHTS)
        self._euler: CompiledEuler | None = (
            None  # made at reset or first use, per shape; kept across resets
        )

    def _clear(self) -> None:
        super()._clear()
        self._table1: Problem | None = None
        self._system_of: tuple[Any, ...] = (None,)

    def reset(self, problem: "Problem", q: np.ndarray) -> None:
        """Cold start; with ``weights="table1"`` prepare the re-weighted problem.

        With forward Euler also load the compiled loop for the problem's shape
        here, so that the first tick does not pay for it.
        """
        super().reset(problem, q)
        if self.settings["weights"] == "table1":
            self._table1 = replace(problem, weights=table1_weights(problem.weights))
        if self.settings["integrator"] == "euler":
            shape = problem.evaluator.spans["A"][2]
            assert shape is not None  # A is a matrix
            m, n = shape
            self._compiled_euler(n, m)

    def _system(self, inst: "Instance") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """W, l of (25) and the bounds of the state, per instance.

        lo = [lb; -inf], hi = [ub; +inf].
        """
        if self._system_of[0] is not inst:
            solved = inst
            if self.settings["weights"] == "table1":
                if self._table1 is None:
                    raise ValueError(
                        "weights='table1' needs reset(problem, q) before the first step"
                    )
                solved = self._table1.instance(inst.q_state, inst.t)
            free = np.full(inst.A.shape[0], np.inf)
            lo, hi = np.concatenate([solved.lb, -free]), np.concatenate([solved.ub, free])
            self._system_of = (inst, solved.W, solved.l, lo, hi)
        return self._system_of[1:]

    def _residual_vector(self, inst: "Instance", y: np.ndarray) -> np.ndarray:
        """Fixed-point residual y - P(y - (W y - l)) of the projection equation."""
        W, l, lo, hi = self._system(inst)
        return y - np.clip(y - (W @ y - l), lo, hi)

    def _rate(self, inst: "Instance") -> float:
        """|W|_F bounds the spectral radius of the linear part (fastest rate / gamma)."""
        return float(np.linalg.norm(self._system(inst)[0]))

    def _advance(self, inst: "Instance", dt: float, y: np.ndarray) -> network.Integration:
        """One period: compiled forward Euler, else the numpy right-hand side.

        The compiled one: :class:`CompiledEuler`.
        """
        if self.settings["integrator"] != "euler":
            return self._integrate(inst, dt, y, *self._dynamics(*self._system(inst)))
        W, l, lo, hi = self._system(inst)
        substeps = self._substeps(inst, dt)
        h = dt / substeps
        euler = self._compiled_euler(inst.n, inst.A.shape[0])
        y = euler(y, W, l, lo[: inst.n], hi[: inst.n], h, self.gain.sampled(self.t, h, substeps))
        return network.Integration(y, substeps, substeps)

    def _compiled_euler(self, n: int, m: int) -> CompiledEuler:
        """The compiled Euler loop for n primal, m dual unknowns.

        SX evaluation if ``QPBENCH_NO_CODEGEN`` is set.
        """
        if self._euler is None or self._euler.shape != (n, m):
            self._euler = CompiledEuler(n, m, compile=not os.environ.get("QPBENCH_NO_CODEGEN"))
        return self._euler

    def _dynamics(
        self, W: np.ndarray, l: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[network.Rhs, network.Rhs]:
        """Right-hand side gamma(t) (-y + P(y - (W y - l))) and its Jacobian."""
        gain = self.gain
        eye = np.eye(W.shape[0])

        def rhs(t: float, y: np.ndarray) -> np.ndarray:
            return gain(t) * (np.clip(y - (W @ y - l), lo, hi) - y)

        def jac(t: float, y: np.ndarray) -> np.ndarray:
            u = y - (W @ y - l)
            free = (u > lo) & (
                u < hi
            )  # the projection's derivative: 1 inside the box, 0 on a bound
            return gain(t) * ((eye - W) * free[:, None] - eye)

        return rhs, jac


class RNNShared(RNN):
    """The same network on the instance every backend solves (``weights="instance"``)."""

    name: ClassVar[str] = "rnn-shared"
    defaults: ClassVar[dict[str, Any]] = {**RNN.defaults, "weights": "instance"}


BACKENDS = {RNN.name: RNN, RNNShared.name: RNNShared}
