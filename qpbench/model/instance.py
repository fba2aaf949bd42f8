"""Problem (22) at one state: the QP in qpsolvers' convention, its KKT system (25), its diagnostics.

:meth:`qpbench.model.problem.Problem.instance` builds an :class:`Instance`
per control tick with one call of the compiled graph (:mod:`qpbench.model.qp`)::

    minimize 1/2 x^T P x + q^T x   s.t.   A x = b,   lb <= x <= ub

with the kinematics it was built from; backends read it and never change it.
:class:`Layout` is what the structure of a persistent solver depends on.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from qpbench.model.codegen import span_view
from qpbench.model.qp import N_TASK


#: Array fields of :class:`Instance` that are outputs of the compiled QP function, by output name.
ARRAY_OUTPUTS = {
    "P": "P",
    "q": "q",
    "A": "A",
    "b": "b",
    "lb": "lb",
    "ub": "ub",
    "J": "J_T",
    "J_rcm": "J_rcm",
    "JdH": "JdH",
    "N": "N",
    "tip": "tip",
    "wrist": "wrist",
    "rcm_error": "E_rcm",
    "v_d": "v_d",
    "v_rcm": "v_rcm",
    "X_d": "X_d",
}


#: The QP's arrays, in the order of :meth:`Instance.qp_data`.
QP_FIELDS = ("P", "q", "A", "b", "lb", "ub")


#: An instance is certified convex when the smallest LDL^T pivot of P exceeds this fraction of its
#: scale.
CONVEXITY_MARGIN = 1e-9


#: Below this manipulability (5) J_T J_T^T counts as singular: the ``condensed`` form is undefined.
SINGULAR_MU = 1e-6


class Layout(NamedTuple):
    """What the structure of a persistent solver depends on (:meth:`Instance.layout`).

    Sizes, which bounds are finite, and which entries of P and A may be
    nonzero (boolean masks stored as bytes, so that layouts compare cheaply).
    """

    n: int
    m: int
    lb_finite: bytes
    ub_finite: bytes
    P_structure: bytes
    A_structure: bytes

    @classmethod
    def of(cls, lb: np.ndarray, ub: np.ndarray, P_mask: np.ndarray, A_mask: np.ndarray) -> "Layout":
        """The layout of a QP with bounds ``lb, ub`` and nonzero masks of P and A."""
        as_bytes = (
            np.isfinite(lb),
            np.isfinite(ub),
            np.asarray(P_mask, bool),
            np.asarray(A_mask, bool),
        )
        return cls(len(lb), len(A_mask), *(np.ascontiguousarray(a).tobytes() for a in as_bytes))

    def P_mask(self) -> np.ndarray:
        """Entries of P that may be nonzero (n x n)."""
        return np.frombuffer(self.P_structure, dtype=bool).reshape(self.n, self.n)

    def A_mask(self) -> np.ndarray:
        """Entries of A that may be nonzero (m x n)."""
        return np.frombuffer(self.A_structure, dtype=bool).reshape(self.m, self.n)


def qp_data_layout(n: int, m: int) -> dict[str, tuple[int, int]]:
    """``name -> (start, size)`` of each array in :meth:`Instance.qp_data`.

    n variables, m equalities.
    """
    sizes = dict(zip(QP_FIELDS, (n * n, n, m * n, m, n, n)))
    starts = np.cumsum([0, *sizes.values()])[:-1].tolist()
    return {name: (start, size) for (name, size), start in zip(sizes.items(), starts)}


class SingularConfiguration(ValueError):
    """J_T J_T^T is singular at the requested state (mu = 0)."""


@dataclass(eq=False)
class Instance:
    """Problem (22) at one state, in qpsolvers' convention, with (25) and diagnostics.

    Built once per control tick by :meth:`Problem.instance`; backends read
    it and must not modify it (it is not frozen only to keep its
    construction cheap).

    An instance made by :meth:`Problem.instance` holds the compiled
    function's output buffer and creates each array field (a view into it)
    on first access; ``dataclasses.replace`` works as on any dataclass and
    gives an ordinary instance.

    ``x = [qdot; psi]`` for ``paper`` and ``projected``, ``x = qdot`` for
    ``condensed`` and ``x = [qdot; s]`` (the tip slack) for ``soft``;
    ``qdot_prev`` is the previous command the box's acceleration bounds start from.  ``J`` and
    ``J_rcm`` are the full 3 x nq Jacobians of (4);
    the RCM rows actually used are ``A[3:3 + n_rcm, :nq]``.
    """

    formulation: str
    t: float
    q_state: np.ndarray
    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    J: np.ndarray
    J_rcm: np.ndarray
    JdH: np.ndarray
    N: np.ndarray
    mu: float
    tip: np.ndarray
    wrist: np.ndarray
    rcm_error: np.ndarray
    X_d: np.ndarray
    v_d: np.ndarray
    v_rcm: np.ndarray
    qdot_prev: np.ndarray | None = None

    @classmethod
    def from_buffer(
        cls,
        flat: np.ndarray,
        spans: dict[str, tuple],
        data_stop: int,
        certified: bool = False,
        layout: Layout | None = None,
        **scalars: Any,
    ) -> Instance:
        """An instance whose array fields are views into ``flat`` at ``spans``.

        The QP's own arrays (:data:`QP_FIELDS`, read by every backend) are made
        at once, the others on first access.  ``scalars`` are the other
        fields; ``flat[:data_stop]`` is :meth:`qp_data`.
        ``certified`` and ``layout`` are what :meth:`certified` and
        :meth:`layout` return; they are not dataclass fields, so that
        ``dataclasses.replace`` gives an uncertified instance.
        """
        inst = cls.__new__(cls)
        inst.__dict__.update(
            scalars, _flat=flat, _spans=spans, _data=flat[:data_stop], _certified=certified
        )
        inst.__dict__.update({name: span_view(flat, spans[name]) for name in QP_FIELDS})
        if layout is not None:
            inst.__dict__["_layout"] = layout
        return inst

    def __getattr__(self, name: str) -> Any:
        """Create an array field from the output buffer (only called while it is missing)."""
        spans = self.__dict__.get("_spans")
        if spans is None or name not in spans:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = self.__dict__[name] = span_view(self.__dict__["_flat"], spans[name])
        return value

    def certified(self) -> bool:
        """Whether the compiled graph that built this instance vouched for it.

        True when its ``checksum`` was finite (every entry of P, q, A, b and of
        the box) and its ``convexity`` margin above :data:`CONVEXITY_MARGIN`
        (P positive definite), with the shapes and the ordered box that
        :meth:`Problem.instance` guarantees: backends may then skip their own
        checks (:func:`qpbench.backends.solution.check_instance`).  False for an
        instance built any other way, ``dataclasses.replace`` included.
        """
        return self.__dict__.get("_certified", False)

    def layout(self) -> Layout:
        """Sizes, finite bounds and nonzero patterns of P and A (:class:`Layout`).

        For an instance of :meth:`Problem.instance`, the problem's: P and A
        with CasADi's structural zeros left out, the same object every tick.
        Otherwise P and A are taken as dense.
        """
        layout = self.__dict__.get("_layout")
        if layout is None:
            dense = np.ones(self.P.shape, bool), np.ones(self.A.shape, bool)
            layout = self.__dict__["_layout"] = Layout.of(self.lb, self.ub, *dense)
        return layout

    def qp_data(self) -> np.ndarray:
        """``[vec(P); q; vec(A); b; lb; ub]`` as one vector; do not modify it.

        Matrices column-major.
        """
        data = self.__dict__.get("_data")
        if data is None:
            parts = [getattr(self, name).ravel(order="F") for name in QP_FIELDS]
            data = self.__dict__["_data"] = np.concatenate(parts)
        return data

    @property
    def n(self) -> int:
        """Number of QP variables."""
        return self.P.shape[0]

    @property
    def nq(self) -> int:
        """Number of joints (the length of qdot)."""
        return self.q_state.shape[0]

    @property
    def n_rcm(self) -> int:
        """Number of RCM equality rows.

        3 for ``paper``, 2 otherwise: projected normal to the shaft.
        """
        return N_TASK if self.formulation == "paper" else N_TASK - 1

    @cached_property
    def W(self) -> np.ndarray:
        """KKT matrix of (25): ``[[P, -A^T], [A, 0]]`` over z = [x; lambda]."""
        n, m = self.P.shape[0], self.A.shape[0]
        W = np.zeros((n + m, n + m))
        W[:n, :n], W[:n, n:], W[n:, :n] = self.P, -self.A.T, self.A
        return W

    @cached_property
    def l(self) -> np.ndarray:  # noqa: E743 - the paper's symbol
        """Right-hand side of (25): ``[-q; b]`` (l11, l12, v_d, v_rcm, vec(I))."""
        return np.concatenate([-self.q, self.b])

    def diagnostics(self) -> dict[str, Any]:
        """Numerical properties of this instance (not on the per-tick path).

        Keys: ``mu``, ``rcm_error_mm``, ``min_eig_P``, ``rank_A``, ``rows_A``,
        ``cond_W``, ``eq_residual`` (least-squares residual of A x = b) and
        ``consistent`` (that residual below 1e-9 (1 + |b|)).
        """
        sv = np.linalg.svd(self.A, compute_uv=False)
        rank = int(np.sum(sv > 1e-10 * sv[0]))
        x_ls = np.linalg.lstsq(self.A, self.b, rcond=None)[0]
        residual = float(np.linalg.norm(self.A @ x_ls - self.b))
        return {
            "mu": self.mu,
            "rcm_error_mm": 1e3 * float(np.linalg.norm(self.rcm_error)),
            "min_eig_P": float(np.linalg.eigvalsh(self.P).min()),
            "rank_A": rank,
            "rows_A": int(self.A.shape[0]),
            "cond_W": float(np.linalg.cond(self.W)),
            "eq_residual": residual,
            "consistent": bool(residual < 1e-9 * (1 + np.linalg.norm(self.b))),
        }
