"""One clock and one percentile rule for every timing qpbench reports.

:class:`Timer` measures a backend's own work with ``time.perf_counter_ns``
(the same clock for every backend); :func:`percentiles` summarizes a series
of timings as the median and percentiles that the summaries and ``qpbench
perf`` report (non-finite entries, e.g. ticks without a solve, left out).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np


class Timer:
    """Context manager measuring the backend's own work with one clock for all backends.

    ``us``, in µs.
    """

    __slots__ = ("start", "us")

    def __enter__(self) -> "Timer":
        self.start = time.perf_counter_ns()
        return self

    def __exit__(self, *exc: object) -> None:
        self.us = (time.perf_counter_ns() - self.start) * 1e-3


def percentiles(values: Sequence[float] | np.ndarray, qs: Sequence[float]) -> list[float | None]:
    """The ``qs``-th percentiles (0-100) of the finite ``values``.

    None for each if none is finite.
    """
    array = np.asarray(values, dtype=float)
    finite = array[np.isfinite(array)]
    if not finite.size:
        return [None] * len(qs)
    return [float(v) for v in np.percentile(finite, qs)]
