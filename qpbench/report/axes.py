"""Axes every figure shares: log only where the values span a decade, and empty panels explained.

:func:`scale_axis` makes an axis logarithmic where its positive values span
:data:`LOG_RATIO` (a decade) or more, else linear from zero, so that a 0.2 %
difference looks like one; :func:`explain_empty` writes in a panel with
nothing drawn why it is empty (``docs/report.md``, "Log or linear", "Empty
panels").
"""

from __future__ import annotations

import textwrap
from collections.abc import Iterable

import matplotlib.ticker
import numpy as np
from matplotlib.axes import Axes

#: An axis is logarithmic where its positive values span at least this ratio (a decade), else
#: linear from zero (:func:`scale_axis`): a log axis over a narrow range magnifies a small
#: difference.
LOG_RATIO = 10.0


def spans_a_decade(values: Iterable[float] | np.ndarray) -> bool:
    """Whether the positive finite ``values`` span :data:`LOG_RATIO` (a decade) or more."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v) & (v > 0)]
    return bool(v.size) and bool(v.max() >= LOG_RATIO * v.min())


def scale_axis(
    ax: Axes, which: str, values: Iterable[float] | np.ndarray, headroom: float = 1.1
) -> bool:
    """A log ``which`` axis (``"x"`` or ``"y"``) where ``values`` span a decade, else a linear one.

    The linear axis starts at zero and ends at ``headroom`` times the largest
    value, so that a 0.2 % difference looks like one; the log one is left to
    autoscaling (or the caller's limits), with ticks at 1, 2 and 5 times the
    powers of ten where the values span under :data:`LOG_RATIO` squared (a
    decade or two would otherwise show one labelled tick).  Every log-axis
    figure decides with this.  Returns whether the axis is logarithmic.
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    log = spans_a_decade(v)
    if log:
        getattr(ax, f"set_{which}scale")("log")
        positive = v[v > 0]
        if positive.max() < LOG_RATIO**2 * positive.min():
            axis = getattr(ax, f"{which}axis")
            axis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(matplotlib.ticker.StrMethodFormatter("{x:g}"))
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    elif v.size and v.max() > 0:
        getattr(ax, f"set_{which}lim")(0.0, headroom * float(v.max()))
    return log


def explain_empty(ax: Axes, why: str) -> None:
    """Say in the middle of a panel with nothing drawn why it is empty.

    No panel stays blank without a reason.
    """
    ax.text(
        0.5,
        0.5,
        textwrap.fill(why, 44),
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize=9,
        color="#555555",
    )
