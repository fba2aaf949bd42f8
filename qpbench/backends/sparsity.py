"""Fixed sparsity patterns, so that persistent solvers are updated in place and never re-analysed.

- :class:`CscPattern`: a fixed CSC pattern of a dense matrix (every entry
  that may be nonzero is stored, zero or not);
- :class:`RowStack`: the constraint matrix ``[A; D]`` of a solver without a
  native box, D a signed selection of the bounded variables;
- :func:`gather`: positions in :meth:`~qpbench.model.instance.Instance.qp_data` of
  a solver's right-hand side, taken in one call per tick;
- :func:`finite_bounds`: the variables with a finite bound.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from qpbench.model.instance import qp_data_layout

if TYPE_CHECKING:
    from qpbench.model.instance import Instance


class CscPattern:
    """A fixed CSC sparsity pattern: every True entry of ``mask`` is stored, zero or not.

    Solvers that update values in place (OSQP ``update(Px=..., Ax=...)``,
    Clarabel ``update``) need the pattern never to change, so a dense block
    is stored in full even where a value happens to be 0.
    """

    def __init__(self, mask: np.ndarray) -> None:
        cols, rows = np.nonzero(mask.T)  # column-major order, rows sorted within a column
        self.rows, self.cols = rows, cols
        self.indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))])
        self.shape = mask.shape
        #: Where each stored entry sits in the column-major vector of the matrix.
        self.positions = cols * mask.shape[0] + rows

    @classmethod
    def upper(cls, mask: np.ndarray) -> "CscPattern":
        """The upper triangle of a symmetric matrix's ``mask``.

        OSQP and Clarabel take P this way.
        """
        return cls(np.triu(mask))

    def values(self, M: np.ndarray) -> np.ndarray:
        """The stored values of dense ``M``, in CSC order.

        One ``take`` from M's column-major vector, a view for the
        column-major arrays of an :class:`~qpbench.model.instance.Instance`.
        """
        return M.ravel(order="F").take(self.positions)

    def matrix(self, M: np.ndarray) -> sp.csc_matrix:
        """Dense ``M`` as a CSC matrix with this pattern."""
        return sp.csc_matrix((self.values(M), self.rows, self.indptr), shape=self.shape)


class RowStack:
    """The constraint matrix ``[A; D]``: A (m x n), D a constant signed selection.

    A is nonzero where ``A_mask``.

    Solvers without a native box take the bounds as rows: D has one row
    ``sign * e_i`` per entry of ``index``.  The pattern is fixed at creation.
    """

    def __init__(self, A_mask: np.ndarray, index: np.ndarray, sign: np.ndarray) -> None:
        m, n = A_mask.shape
        self.m = m
        self.D = D = np.zeros((len(index), n))
        D[np.arange(len(index)), index] = sign
        self.pattern = CscPattern(np.vstack([A_mask, D != 0]))
        rows, cols = self.pattern.rows, self.pattern.cols
        from_D = np.flatnonzero(rows >= m)
        self._from_A = np.flatnonzero(rows < m)
        self._A_positions = cols[self._from_A] * m + rows[self._from_A]  # where they sit in vec(A)
        self._values = np.zeros(len(rows))
        self._values[from_D] = D[rows[from_D] - m, cols[from_D]]

    def values(self, A: np.ndarray) -> np.ndarray:
        """Stored values of ``[A; D]`` in CSC order (a buffer that the next call overwrites)."""
        self._values.put(self._from_A, A.ravel(order="F").take(self._A_positions))
        return self._values

    def box_duals(self, z_D: np.ndarray) -> np.ndarray:
        """The duals of the bounds, ``D^T z_D``, from the duals ``z_D`` of the rows of D.

        qpsolvers' ``z_box``.
        """
        return self.D.T @ z_D

    def matrix(self, A: np.ndarray) -> sp.csc_matrix:
        """``[A; D]`` as a CSC matrix."""
        pattern = self.pattern
        return sp.csc_matrix(
            (self.values(A).copy(), pattern.rows, pattern.indptr), shape=pattern.shape
        )


def gather(inst: "Instance", parts: list[tuple[str, np.ndarray | None]]) -> np.ndarray:
    """Positions in :meth:`~qpbench.model.instance.Instance.qp_data` of the entries ``parts``.

    Concatenated.

    ``parts`` is a list of ``(name, index)``, ``name`` one of P, q, A, b, lb,
    ub and ``index`` the entries of that array (None: all of them).  Taking
    ``inst.qp_data()`` at these positions builds a solver's right-hand side in
    one call per tick.
    """
    layout = qp_data_layout(inst.P.shape[0], inst.A.shape[0])
    positions = []
    for name, index in parts:
        start, size = layout[name]
        positions.append(start + (np.arange(size) if index is None else np.asarray(index)))
    return np.concatenate(positions)


def finite_bounds(inst: "Instance") -> tuple[np.ndarray, np.ndarray]:
    """Indices of the finite lower and upper bounds of ``x``."""
    return np.flatnonzero(np.isfinite(inst.lb)), np.flatnonzero(np.isfinite(inst.ub))
