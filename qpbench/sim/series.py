"""The per-tick records of a closed-loop run: preallocated arrays, their size limit, their keys.

:class:`Series` is what :func:`qpbench.sim.harness.simulate` fills tick by
tick; :func:`run_ticks` refuses, before anything is allocated, a run whose
records would not fit :data:`MAX_SERIES_BYTES`.
"""

from __future__ import annotations

import math

import numpy as np

from qpbench.model.problem import Problem
from qpbench.sim.metrics import rcm_error_mm, tip_error_mm
from qpbench.sim.plant import Plant

#: Most memory the per-tick series of one run may take; a longer run is refused before it starts
#: (about 3.7 million ticks, an hour at 1 kHz, for 7 joints; computing the summary and writing the
#: series need about as much again).
MAX_SERIES_BYTES = 2**30
#: Keys of ``RunResult.series`` recorded by :func:`qpbench.sim.harness.simulate`, in file order.
SERIES_KEYS = (
    "t",
    "q",
    "qdot",
    "qdot_cmd",
    "tip",
    "wrist",
    "X_d",
    "mu",
    "solve_us",
    "tick_us",
    "plant_us",
    "status",
    "torque_saturated",
    "primal_residual",
)


class Series:
    """Preallocated per-tick records of a run of ``n`` ticks of ``dt`` seconds.

    ``t`` (s, ``k dt``); ``q``, ``qdot`` measured (rad, rad/s; views of one
    ``state`` row ``[q; qdot]`` per tick, filled by one plant call) and
    ``qdot_cmd`` applied (rad/s); ``tip``, ``wrist`` measured and ``X_d``
    desired (m, filled after the loop); ``mu``; ``solve_us`` (the backend's
    own clock), ``tick_us`` (instance build + solve), ``plant_us`` (the rest
    of the tick: state read, checks, plant step, recording); ``status``
    (codes of :data:`STATUS_NAMES`); ``torque_saturated`` (bool: the plant
    clipped some joint torque at its effort limit in the tick,
    ``Plant.saturated``); ``primal_residual`` (the harness's own check of the
    applied step, :func:`qpbench.sim.checks.primal_residual`; NaN where the
    tick was held or not checked).  ``mu`` and ``solve_us`` are NaN where the
    instance could not be built.
    """

    def __init__(self, n: int, nq: int, dt: float) -> None:
        self.t = np.arange(n) * dt  # bit for bit k * dt
        self.state = np.zeros((n, 2 * nq))
        self.q, self.qdot, self.qdot_cmd = self.state[:, :nq], self.state[:, nq:], np.zeros((n, nq))
        self.tip, self.wrist, self.X_d = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.mu, self.solve_us = np.full(n, np.nan), np.full(n, np.nan)
        self.tick_us, self.plant_us = np.zeros(n), np.zeros(n)
        self.status = np.zeros(n, dtype=np.int8)
        self.torque_saturated = np.zeros(n, dtype=bool)
        self.primal_residual = np.full(n, np.nan)

    @staticmethod
    def bytes_per_tick(nq: int) -> int:
        """Bytes that one tick of a run of ``nq`` joints allocates in the series.

        Views not counted.
        """
        one = Series(1, nq, 1.0)
        return sum(
            a.nbytes for a in vars(one).values() if isinstance(a, np.ndarray) and a.base is None
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The series of :data:`SERIES_KEYS`, each a contiguous array."""
        return {key: np.ascontiguousarray(getattr(self, key)) for key in SERIES_KEYS}


def fill_positions(rec: Series, problem: Problem, plant: Plant) -> None:
    """Fill ``tip``, ``wrist`` (the plant's bodies at the recorded q) and ``X_d`` of a record."""
    rec.tip[:], rec.wrist[:] = plant.body_positions(rec.q)
    rec.X_d[:] = problem.trajectory.sample(rec.t)


def run_ticks(problem: Problem, duration: float | None = None) -> int:
    """Control ticks of a run of ``duration`` s, checked before anything is allocated.

    ``duration`` defaults to the scenario's.

    Raises ``ValueError`` naming the duration (the scenario file's key when
    it is the scenario's) if it is not a finite number of at least one
    control period, or if the run's per-tick series would take more than
    :data:`MAX_SERIES_BYTES` (``Series.bytes_per_tick`` per tick).
    """
    where = f"{problem.source}: duration" if duration is None else "duration"
    duration = problem.duration if duration is None else duration
    if not (isinstance(duration, (int, float, np.floating)) and math.isfinite(duration)):
        raise ValueError(f"{where}: expected a finite number of seconds, got {duration!r}")
    ticks = float(duration) / problem.dt
    if not math.isfinite(ticks) or ticks * Series.bytes_per_tick(problem.q0.size) > 2**62:
        raise ValueError(
            f"{where}: {duration:g} s is {ticks:.3g} ticks of {problem.dt:g} s, far beyond what a "
            f"run can store ({_most(problem)})"
        )
    n = round(ticks)
    if n < 1:
        raise ValueError(
            f"{where}: must be at least one control period ({problem.dt:g} s), got {duration!r}"
        )
    per_tick = Series.bytes_per_tick(problem.q0.size)
    if n * per_tick > MAX_SERIES_BYTES:
        raise ValueError(
            f"{where}: {duration:g} s is {n:.3g} ticks of {problem.dt:g} s, whose series would "
            f"take {n * per_tick / 2**30:.3g} GiB; the limit is {MAX_SERIES_BYTES / 2**30:g} GiB "
            f"(qpbench.sim.series.MAX_SERIES_BYTES), {_most(problem)}"
        )
    return n


def _most(problem: Problem) -> str:
    """The longest run :data:`MAX_SERIES_BYTES` allows for ``problem``: its ticks and seconds."""
    most = MAX_SERIES_BYTES // Series.bytes_per_tick(problem.q0.size)
    return f"at most {most} ticks = {most * problem.dt:.3g} s here"


def series_dict(rec: Series, problem: Problem) -> dict[str, np.ndarray]:
    out = rec.arrays()
    out["tip_error_mm"], out["rcm_error_mm"] = tip_error_mm(rec), rcm_error_mm(rec, problem)
    return out
