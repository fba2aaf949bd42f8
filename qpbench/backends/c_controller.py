"""A compiled tick loaded with ctypes: :class:`CController`, one C call per control period.

:func:`load_tick` builds the tick of a problem (:func:`qpbench.backends.compiled_tick.build`)
and loads it; :class:`CController` sets its constants, keeps its DAQP workspace between ticks
and reads back the command, the status and the QP data it solved.
"""

from __future__ import annotations

import ctypes
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from qpbench.backends.c_sources import HIERARCHY_TICK, QP_TICK, Flavour
from qpbench.backends.compiled_tick import INFO, TickInfo, build
from qpbench.model.instance import Instance, qp_data_layout

if TYPE_CHECKING:
    from qpbench.model.problem import Problem

_p = ctypes.c_void_p


class CController:
    """The C controller of one problem's formulation, through ctypes.

    ``tick(q, t, qdot_prev)`` runs ``qpbench_controller_tick`` on preallocated
    buffers and returns the status code; :attr:`qdot`, :attr:`x` and
    :meth:`info` read its results (overwritten by the next call).
    """

    def __init__(self, library: Path, problem: "Problem", flavour: Flavour = QP_TICK) -> None:
        self.lib = ctypes.CDLL(str(library))
        self.flavour = flavour
        qp = problem.evaluator.function
        self.nq, self.n, self.m = (
            qp.nnz_in(qp.index_in("q_state")),
            qp.size1_out(qp.index_out("P")),
            qp.size1_out(qp.index_out("A")),
        )
        self.shape = (self.nq,)
        for name, restype, argtypes in (
            ("qpbench_controller_new", _p, []),
            ("qpbench_controller_set", ctypes.c_int, [_p, ctypes.c_char_p, ctypes.c_double]),
            ("qpbench_controller_set_params", None, [_p, _p]),
            ("qpbench_controller_reset", None, [_p]),
            (
                "qpbench_controller_tick",
                ctypes.c_int,
                None,
            ),  # called with ctypes objects: no conversions
            ("qpbench_controller_solve", ctypes.c_int, [_p, _p, ctypes.c_int, _p]),
            ("qpbench_controller_solution", ctypes.POINTER(ctypes.c_double), [_p]),
            ("qpbench_controller_data", ctypes.POINTER(ctypes.c_double), [_p]),
            ("qpbench_controller_free", None, [_p]),
        ):
            entry = getattr(self.lib, name)
            entry.restype = restype
            if argtypes is not None:
                entry.argtypes = argtypes
        self._handle = self.lib.qpbench_controller_new()
        if not self._handle:
            raise MemoryError("qpbench_controller_new failed")
        self._free = self.lib.qpbench_controller_free
        self.q, self.qdot_prev, self.qdot = np.zeros(self.nq), np.zeros(self.nq), np.zeros(self.nq)
        self.record = np.zeros(1, INFO)
        #: Views of the controller's own x and QP data (valid as long as this object lives).
        self.x = np.ctypeslib.as_array(
            self.lib.qpbench_controller_solution(self._handle), (self.n,)
        )
        data_size = sum(size for _, size in qp_data_layout(self.n, self.m).values())
        self.data = np.ctypeslib.as_array(
            self.lib.qpbench_controller_data(self._handle), (data_size,)
        )
        self._input = np.zeros(data_size)
        self._tick = self.lib.qpbench_controller_tick
        self._solve = self.lib.qpbench_controller_solve
        self._args = (_p(self._handle), _p(self.q.ctypes.data))
        self._out = (_p(self.qdot.ctypes.data), _p(self.record.ctypes.data))
        self._prev = _p(self.qdot_prev.ctypes.data)
        self._zeros = np.zeros(self.nq)
        self._no_command = _p(self._zeros.ctypes.data)
        self.set_params(problem.params)

    def __del__(self) -> None:
        handle, self._handle = getattr(self, "_handle", None), None
        if handle:
            self._free(handle)

    def set(self, name: str, value: float) -> None:
        """Set ``accuracy`` or a DAQP setting (``flavour.settable``).

        ValueError naming an unknown one.
        """
        if self.lib.qpbench_controller_set(self._handle, name.encode(), float(value)) != 0:
            known = ", ".join(self.flavour.settable)
            raise ValueError(
                f"unknown setting {name!r} of the compiled DAQP tick; known: accuracy, {known}"
            )

    def set_params(self, params: np.ndarray) -> None:
        """The problem's constants (``Problem.params``); drops the warm start."""
        params = np.ascontiguousarray(params, dtype=float)
        self.lib.qpbench_controller_set_params(self._handle, params.ctypes.data)

    def reset(self) -> None:
        """Drop the warm start and the previous command."""
        self.lib.qpbench_controller_reset(self._handle)

    def tick(self, q: np.ndarray, t: float, qdot_prev: np.ndarray | None = None) -> int:
        """One tick at ``q``, ``t`` and previous command ``qdot_prev``.

        ``qdot_prev`` None: zeros, as ``Problem.instance``.
        """
        self.q[:] = q
        if qdot_prev is None:
            return self._tick(*self._args, self._no_command, ctypes.c_double(t), *self._out)
        self.qdot_prev[:] = qdot_prev
        return self._tick(*self._args, self._prev, ctypes.c_double(t), *self._out)

    def solve(self, data: np.ndarray, certified: bool) -> int:
        """The same solve on given QP data ``[vec(P); q; vec(A); b; lb; ub]``.

        See :meth:`Instance.qp_data`.
        """
        self._input[:] = data
        return self._solve(self._handle, self._input.ctypes.data, int(certified), self._out[1])

    def instance(self) -> "Instance":
        """The QP data of the last tick as an uncertified Instance (views, no copy).

        An :class:`~qpbench.model.instance.Instance`.

        What :func:`qpbench.backends.solution.check_instance` and ``step_result`` read
        to word a tick that is not solved.
        """
        layout = qp_data_layout(self.n, self.m)
        shapes = {"P": (self.n, self.n), "A": (self.m, self.n)}
        spans = {
            name: (start, start + size, shapes.get(name)) for name, (start, size) in layout.items()
        }
        return Instance.from_buffer(self.data, spans, self.data.size, q_state=self.q)

    def info(self) -> TickInfo:
        """The last tick's ``qpbench_tick_info``."""
        return TickInfo(*self.record.item())


def load_tick(problem: "Problem", flavour: Flavour = QP_TICK) -> CController | None:
    """:func:`build` and load the tick of ``problem`` (constants set).

    None where it cannot be compiled.

    The hierarchy's tick is refused (with a warning) unless the DAQP it links
    reads back DAQP's documented defaults through the declared API
    (``qpbench_daqp_abi`` of ``qpbench_hierarchy.c``).
    """
    library = build(problem, flavour)
    if library is None:
        return None
    tick = CController(library, problem, flavour)
    if flavour is HIERARCHY_TICK and tick.lib.qpbench_daqp_abi() != 0:
        warnings.warn(
            "the installed daqp does not match the C API the hierarchy's tick declares "
            "(qpbench/c/daqp_hqp_api.h): running the Python path instead",
            stacklevel=2,
        )
        return None
    return tick
