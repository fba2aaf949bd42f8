"""Backend ``vprnn``: the varying-parameter recurrent neural network (26)-(29) of Hu et al.

The network state z = [qdot; psi; lambda1; lambda2; lambda3] (or [qdot; lambda]
for the ``condensed`` formulation) drives the error of the KKT system (25)

    delta = W z - l                                              (26)
    d(delta)/dt = -gamma(t) phi(delta)                           (27), (28)
    W zdot = -Wdot z + ldot - gamma(t) phi(W z - l)              (29)

to zero, gamma(t) = beta exp(t) in the paper (here a setting, default
``capped``).  W and l are the instance's (``inst.W``, ``inst.l``), so the
network runs on every formulation (31, 30 or 12 unknowns).

Over the control period [t_{k-1}, t_k] W(t) and l(t) are the straight lines
between the previous instance and the current one, so Wdot = (W_k - W_{k-1})/dt
and ldot = (l_k - l_{k-1})/dt are finite differences between consecutive
instances -- and the exact derivatives of that path.  Integrators:

``exact`` (default)
    (27) is elementwise, so delta(t_k) follows from delta(t_{k-1}) in closed form
    (``network.saturation_flow``) whatever path W(t), l(t) takes between the two
    instances, and z(t_k) = W_k^-1 (l_k + delta(t_k)) by (26): the continuous
    network at the sample times, one linear solve per tick.
``euler``
    ``substeps`` forward-Euler steps of (29) per period: the discrete-time
    network; stable only while h gamma(t) < 2 (h = dt / substeps).
a ``solve_ivp`` method (``RK45``, ``LSODA``, ``Radau``, ...)
    (29) integrated adaptively; the implicit methods get its Jacobian.

W is singular in the ``paper`` formulation (the 3 RCM rows have rank 2), so
``linear_solve="auto"`` solves W zdot = r (and W z = l + delta) in the
least-squares sense (minimum norm, ``rcond``) there and by LU elsewhere.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, ClassVar

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dgesv

from qpbench.backends import network, neural

if TYPE_CHECKING:
    from qpbench.model.instance import Instance

#: The backends of this module, read by discovery without importing it (qpbench.backends.registry).
PROVIDES = ("vprnn", "vprnn-paper")
#: Read by ``qpbench list`` without importing this module (qpbench.backends.catalog).
KIND = "neural"
REQUIRES = ()

LinearSolve = Callable[[np.ndarray, np.ndarray], np.ndarray]
LINEAR_SOLVES = ("auto", "lu", "lstsq")


def lu_solve(W: np.ndarray, r: np.ndarray) -> np.ndarray:
    """W x = r by LU with partial pivoting (LAPACK ``gesv``).

    A singular W raises ``LinAlgError``.
    """
    x, info = dgesv(W, r)[2:]
    if info > 0:
        raise np.linalg.LinAlgError(
            f"W is exactly singular (zero pivot {info}); use linear_solve='lstsq'"
        )
    return x


class VPRNN(neural.NeuralBackend):
    """The paper's VPRNN (29) on the instance's KKT system (25); see the module docstring.

    Settings (besides those of :class:`NeuralBackend`): ``delta_minus``,
    ``delta_plus`` (bounds of the saturation (28), ``delta_minus < 0 <
    delta_plus``, may be infinite), ``linear_solve`` (``auto``, ``lu``,
    ``lstsq``) and ``rcond`` (relative cut-off of the least-squares solve).
    After a step with an ODE integrator, ``W_dot`` and ``l_dot`` hold the
    derivatives used.
    """

    name: ClassVar[str] = "vprnn"
    inequality_refusal: ClassVar[str] = (
        "the network drives the KKT equalities (25) to zero, without the slack's bound"
    )
    box_refusal: ClassVar[str] = (
        "the network drives the KKT equalities (25) to zero without the box and its command is "
        "clipped to it, whose acceleration bounds bind from rest (0.011 rad/s per joint)"
    )
    integrators: ClassVar[tuple[str, ...]] = ("exact", "euler", *network.IVP_METHODS)
    defaults: ClassVar[dict[str, Any]] = {
        **neural.NeuralBackend.defaults,
        "gain": "capped",
        "integrator": "exact",
        "substeps": 1,
        "delta_minus": -10.0,
        "delta_plus": 10.0,
        "linear_solve": "auto",
        "rcond": 1e-10,
    }

    def __init__(self, preset: str = "default", **settings: Any) -> None:
        super().__init__(preset, **settings)
        lo, hi = self.settings["delta_minus"], self.settings["delta_plus"]
        if not (lo < 0.0 < hi):
            raise ValueError(
                f"settings delta_minus={lo!r}, delta_plus={hi!r}: need delta_minus < 0 < delta_plus"
            )
        network.check_choice("linear_solve", self.settings["linear_solve"], LINEAR_SOLVES)

    def _clear(self) -> None:
        super()._clear()
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        self.W_dot: np.ndarray | None = None
        self.l_dot: np.ndarray | None = None

    def _residual_vector(self, inst: "Instance", z: np.ndarray) -> np.ndarray:
        """delta = W z - l (26)."""
        return inst.W @ z - inst.l

    def _linear_solve(self, inst: "Instance") -> LinearSolve:
        mode = self.settings["linear_solve"]
        if mode == "lu" or (mode == "auto" and inst.formulation != "paper"):
            return lu_solve
        return self._lstsq

    def _lstsq(self, W: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Minimum-norm least-squares solution of W x = r (W singular: ``paper``).

        LAPACK ``gelsy`` (complete orthogonal factorization); singular values
        below ``rcond`` times the largest count as zero.
        """
        return scipy.linalg.lstsq(
            W, r, cond=self.settings["rcond"], lapack_driver="gelsy", check_finite=False
        )[0]

    def _advance(self, inst: "Instance", dt: float, z: np.ndarray) -> network.Integration:
        W, l = inst.W, inst.l
        prev = self._previous
        W0, l0 = prev if prev is not None and prev[0].shape == W.shape else (W, l)
        self._previous = (W, l)
        solve = self._linear_solve(inst)
        s = self.settings
        t0 = self.t
        if s["integrator"] == "exact":
            G = self.gain.integral(t0, t0 + dt)
            delta = network.saturation_flow(W0 @ z - l0, G, s["delta_minus"], s["delta_plus"])
            return network.Integration(solve(W, l + delta), 1, 0)
        self.W_dot, self.l_dot = (W - W0) / dt, (l - l0) / dt
        return self._integrate(inst, dt, z, *self._dynamics(W0, l0, t0, solve))

    def _dynamics(
        self, W0: np.ndarray, l0: np.ndarray, t0: float, solve: LinearSolve
    ) -> tuple[network.Rhs, network.Rhs]:
        """Right-hand side zdot of (29) along W(t) = W0 + (t - t0) Wdot, and its Jacobian."""
        W_dot, l_dot, gain = self.W_dot, self.l_dot, self.gain
        assert W_dot is not None and l_dot is not None  # set by _advance before it integrates
        lo, hi = self.settings["delta_minus"], self.settings["delta_plus"]

        def rhs(t: float, z: np.ndarray) -> np.ndarray:
            W = W0 + (t - t0) * W_dot
            delta = W @ z - (l0 + (t - t0) * l_dot)
            return solve(W, l_dot - W_dot @ z - gain(t) * network.saturate(delta, lo, hi))

        def jac(t: float, z: np.ndarray) -> np.ndarray:
            W = W0 + (t - t0) * W_dot
            delta = W @ z - (l0 + (t - t0) * l_dot)
            linear = (delta > lo) & (delta < hi)  # phi' = 1 inside the bounds, 0 where saturated
            return -solve(W, W_dot + gain(t) * W * linear[:, None])

        return rhs, jac


class VPRNNPaper(VPRNN):
    """VPRNN exactly as the paper gives it: gain beta exp(t) (27), forward Euler at
    the control period, no joint box ((29) has none).

    Kept so the benchmark shows what the faithful version does: the fixed
    step diverges once ``dt beta exp(t) > 2`` (t = ln(2 / (dt beta)) = 0.69 s at
    1 kHz), the divergence is caught and every later step fails (the robot
    holds), and box violations are only counted.  ``vprnn`` is the sound variant.
    """

    name: ClassVar[str] = "vprnn-paper"
    defaults: ClassVar[dict[str, Any]] = {
        **VPRNN.defaults,
        "gain": "exp",
        "integrator": "euler",
        "projection": "off",
    }


BACKENDS = {"vprnn": VPRNN, "vprnn-paper": VPRNNPaper}
