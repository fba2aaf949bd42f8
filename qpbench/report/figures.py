"""Figures of a comparison, after the paper's Figs. 4-8, plus latency, Pareto and stress figures.

Every time figure takes ``runs``: a mapping from backend name to its time
series (see :func:`qpbench.sim.harness.run`) and returns a matplotlib figure.
Backends whose series are equal to plotting precision in every time figure
(:func:`behaviour_groups`) are drawn once, as one line whose legend entry
names the group; the other lines get distinct colours and line styles.
Legends sit outside the data.  :func:`write_figures` saves them all,
atomically, as PNG; :func:`pareto_figure` (accuracy against median solve
latency), :func:`bench_pareto_figure` (the same for an instance benchmark) and
:func:`stress_figure` (one row of panels per scenario) rank the backends.
"""

from __future__ import annotations

import io
import math
import textwrap
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal


import matplotlib.patheffects as path_effects
import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from qpbench.common.files import write_atomic

Series = dict[str, np.ndarray]
#: The layout engines a :class:`~matplotlib.figure.Figure` takes by name.
Layout = Literal["constrained", "compressed", "tight"]

#: Two series are "equal to plotting precision" when they differ by at most this fraction of the
#: axis span everywhere: 1/400 of an axis about 3.5 inches (385 pixels at the 110 dpi of
#: :func:`write_figures`) is under a pixel.
PLOT_PRECISION = 1.0 / 400.0
#: Error figures are drawn on log axes, with values floored here (mm).
LOG_FLOOR_MM = 1e-6
#: Distinct colours (Tableau 10, reordered so that neighbours contrast) and line styles, cycled
#: together: the first 20 lines all differ in their (colour, style) pair, the first 10 in colour,
#: and neighbours in both.
PALETTE = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#7f7f7f",
)
LINESTYLES = ("-", "--", "-.", ":")
#: Status code of a failed (held) tick in the ``status`` series
#: (``qpbench.sim.metrics.STATUS_NAMES``).
FAILED_STATUS = 2


def subplots(
    *grid: int,
    figsize: tuple[float, float] | None = None,
    layout: Layout | None = None,
    **options: Any,
) -> tuple[Figure, Any]:
    """A figure and its grid of axes, as ``pyplot.subplots`` makes them.

    Without pyplot's global state.

    The figure gets its own Agg canvas (labels can be measured before it is
    saved, :func:`save`): no backend is selected, nothing happens at import.
    """
    fig = new_figure(figsize, layout)
    return fig, fig.subplots(*grid, **options)


def new_figure(figsize: tuple[float, float] | None = None, layout: Layout | None = None) -> Figure:
    """An empty figure on its own Agg canvas (see :func:`subplots`)."""
    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


@dataclass(frozen=True)
class Group:
    """Backends with the same behaviour, drawn as one line.

    Attributes
    ----------
    members : tuple of str
        Backend names, in the order of ``runs``; the first one's series is drawn.
    label : str
        Legend entry: the name, or the group's size, kind and names.
    style : dict
        Keyword arguments of ``Axes.plot`` (colour, line style, width, z-order).
    """

    members: tuple[str, ...]
    label: str
    style: dict[str, Any]

    @property
    def name(self) -> str:
        """The backend whose series represents the group."""
        return self.members[0]


# ---------------------------------------------------------------- grouping and styles


def plotted_quantities(series: Series) -> dict[str, np.ndarray]:
    """What the time figures draw of one run, in axis coordinates, one column per line.

    Tip position (mm, Fig. 4), ``log10`` of the tip and RCM errors (mm,
    floored at :data:`LOG_FLOOR_MM`: Figs. 5 and 6 are log plots), mu (Fig. 7)
    and the joint angles (deg, Fig. 8).
    """
    return {
        "tip": 1e3 * np.asarray(series["tip"], dtype=float).reshape(len(series["t"]), -1),
        "tip_error": np.log10(
            np.maximum(np.asarray(series["tip_error_mm"], dtype=float), LOG_FLOOR_MM)
        )[:, None],
        "rcm_error": np.log10(
            np.maximum(np.asarray(series["rcm_error_mm"], dtype=float), LOG_FLOOR_MM)
        )[:, None],
        "mu": np.asarray(series["mu"], dtype=float)[:, None],
        "q": np.rad2deg(np.asarray(series["q"], dtype=float).reshape(len(series["t"]), -1)),
    }


def behaviour_groups(
    runs: Mapping[str, Series], precision: float = PLOT_PRECISION
) -> list[list[str]]:
    """Backends whose time figures coincide, as groups of names (in the order of ``runs``).

    Two runs coincide when they have the same time stamps and every quantity
    of :func:`plotted_quantities` differs by at most ``precision`` times that
    quantity's span over all runs (its axis range), NaN where the other is NaN.
    A run joins the first group whose first member it coincides with.
    """
    coords = {name: plotted_quantities(series) for name, series in runs.items()}
    tolerance = {key: precision * span for key, span in _spans(coords).items()}
    groups: list[list[str]] = []
    for name in runs:
        for group in groups:
            if _coincide(runs[group[0]], runs[name], coords[group[0]], coords[name], tolerance):
                group.append(name)
                break
        else:
            groups.append([name])
    return groups


def _spans(coords: Mapping[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray | float]:
    """Range of each quantity's columns over all runs.

    0 where none is finite, or where widths differ.
    """
    spans: dict[str, np.ndarray | float] = {}
    for key in next(iter(coords.values()), {}):
        blocks = [c[key] for c in coords.values()]
        if len({b.shape[1] for b in blocks}) != 1:
            spans[key] = 0.0
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column has no range
            stacked = np.vstack(blocks)
            spans[key] = np.nan_to_num(np.nanmax(stacked, axis=0) - np.nanmin(stacked, axis=0))
    return spans


def _coincide(
    a: Series,
    b: Series,
    ca: dict[str, np.ndarray],
    cb: dict[str, np.ndarray],
    tolerance: Mapping[str, np.ndarray | float],
) -> bool:
    if not np.array_equal(np.asarray(a["t"]), np.asarray(b["t"])):
        return False
    for key, x in ca.items():
        y = cb[key]
        if x.shape != y.shape or not np.array_equal(np.isnan(x), np.isnan(y)):
            return False
        finite = ~np.isnan(x)
        if np.any(np.abs(x - y)[finite] > np.broadcast_to(tolerance[key], x.shape)[finite]):
            return False
    return True


def backend_kinds(names: Iterable[str]) -> dict[str, bool]:
    """``name -> is_qp`` for the names the registry knows (a folder may hold others)."""
    from qpbench.backends.registry import registry

    available = registry().available
    return {n: bool(getattr(available[n], "is_qp", True)) for n in names if n in available}


def group_label(
    members: Sequence[str], kinds: Mapping[str, bool] | None = None, width: int = 44
) -> str:
    """Legend entry of a group, wrapped.

    Its name, or e.g. ``"11 QP solvers, one curve: daqp-native, ..."``.
    """
    if len(members) == 1:
        return members[0]
    kinds = kinds or {}
    qp = [m for m in members if kinds.get(m) is True]
    if len(qp) == len(members):
        head = f"{len(members)} QP solvers, one curve:"
    elif qp and all(m in kinds for m in members):
        others = ", ".join(m for m in members if not kinds[m])
        head = f"{len(members)} backends, one curve ({len(qp)} QP solvers, {others}):"
    else:
        head = f"{len(members)} backends, one curve:"
    return head + "\n" + textwrap.fill(", ".join(members), width)


def line_style(index: int, size: int = 1) -> dict[str, Any]:
    """Style of the ``index``-th line: colour and line style cycle together.

    A group is drawn wider, underneath.
    """
    wide = size > 1
    return {
        "color": PALETTE[index % len(PALETTE)],
        "ls": LINESTYLES[index % len(LINESTYLES)],
        "lw": 2.8 if wide else 1.4,
        "alpha": 0.85 if wide else 1.0,
        "zorder": 2 if wide else 3,
    }


def make_groups(runs: Mapping[str, Series], kinds: Mapping[str, bool] | None = None) -> list[Group]:
    """The :class:`Group` of every distinct behaviour in ``runs``, styled.

    In the order of ``runs``.
    """
    return [
        Group(tuple(members), group_label(members, kinds), line_style(i, len(members)))
        for i, members in enumerate(behaviour_groups(runs))
    ]


def outside_legend(
    fig: Figure, handles: list[Artist] | None = None, labels: list[str] | None = None
) -> None:
    """The figure's legend to the right of every axes (constrained layout makes room)."""
    if handles is None or labels is None:
        handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=8, frameon=False)


# ---------------------------------------------------------------- time figures


def _time_figure(
    runs: Mapping[str, Series], groups: list[Group], key: str, ylabel: str, title: str, log: bool
) -> Figure:
    fig, ax = subplots(figsize=(11, 4.2), layout="constrained")
    for group in groups:
        series = runs[group.name]
        values = np.asarray(series[key], dtype=float)
        ax.plot(
            series["t"],
            np.maximum(values, LOG_FLOOR_MM) if log else values,
            label=group.label,
            **group.style,
        )
    ax.set(xlabel="time [s]", ylabel=ylabel, title=title)
    if log:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    outside_legend(fig)
    return fig


def _desired(ax: Axes, x: np.ndarray, y: np.ndarray) -> None:
    """The desired path, on top of every backend: black dashes with a white halo."""
    halo = [path_effects.Stroke(linewidth=3.6, foreground="white"), path_effects.Normal()]
    ax.plot(
        x, y, color="black", ls=(0, (4, 2)), lw=1.6, zorder=10, label="desired", path_effects=halo
    )


def trajectory_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 4: tip position against the desired one (drawn on top), per axis and seen from above."""
    fig = new_figure((13, 6), "constrained")
    grid = fig.add_gridspec(3, 2)
    first = next(iter(runs.values()))
    top = fig.add_subplot(grid[:, 1])
    for axis, label in enumerate("xyz"):
        ax = fig.add_subplot(grid[axis, 0])
        for group in groups:
            series = runs[group.name]
            ax.plot(series["t"], 1e3 * series["tip"][:, axis], **group.style)
        _desired(ax, first["t"], 1e3 * first["X_d"][:, axis])
        ax.set(ylabel=f"{label} [mm]")
        ax.ticklabel_format(useOffset=False, axis="y")
        ax.grid(alpha=0.3)
        if axis == 2:
            ax.set_xlabel("time [s]")
    for group in groups:
        tip = runs[group.name]["tip"]
        top.plot(1e3 * tip[:, 0], 1e3 * tip[:, 1], label=group.label, **group.style)
    _desired(top, 1e3 * first["X_d"][:, 0], 1e3 * first["X_d"][:, 1])
    top.set(xlabel="x [mm]", ylabel="y [mm]", title="tool tip seen from above", aspect="equal")
    top.grid(alpha=0.3)
    handles, labels = top.get_legend_handles_labels()
    outside_legend(fig, handles[-1:] + handles[:-1], labels[-1:] + labels[:-1])  # "desired" first
    fig.suptitle("Fig. 4 - trajectory tracking")
    return fig


def tip_error_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 5: tip error |E_end| over time."""
    return _time_figure(
        runs, groups, "tip_error_mm", "tip error [mm]", "Fig. 5 - end-effector error", log=True
    )


def rcm_error_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 6: RCM error |E_rcm| over time."""
    return _time_figure(
        runs, groups, "rcm_error_mm", "RCM error [mm]", "Fig. 6 - RCM error", log=True
    )


def manipulability_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 7: manipulability index mu over time."""
    return _time_figure(
        runs, groups, "mu", "manipulability mu", "Fig. 7 - manipulability index", log=False
    )


def joint_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 8: joint angles, one panel per joint (as many as the recorded q has columns)."""
    nq = np.asarray(next(iter(runs.values()))["q"]).shape[1]
    rows = math.ceil(nq / 2)
    fig, axes = subplots(
        rows, 2, figsize=(13, 2 * rows), sharex=True, layout="constrained", squeeze=False
    )
    for j, ax in enumerate(axes.flat[:nq]):
        for group in groups:
            series = runs[group.name]
            ax.plot(series["t"], np.rad2deg(series["q"][:, j]), label=group.label, **group.style)
        ax.set(ylabel=f"q{j + 1} [deg]")
        ax.grid(alpha=0.3)
    for ax in axes.flat[nq:]:
        ax.axis("off")
    for ax in axes.flat[max(nq - 2, 0) : nq]:  # the lowest panel of each column
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel("time [s]")
    outside_legend(fig)
    fig.suptitle("Fig. 8 - joint angles")
    return fig


def save(fig: Figure, path: Path, dpi: int = 110) -> None:
    """Save ``fig`` as PNG, atomically, and close it."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    write_atomic(path, buffer.getvalue())
