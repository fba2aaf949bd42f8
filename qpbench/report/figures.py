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
import json
import math
import textwrap
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.patheffects as path_effects  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.transforms import Bbox  # noqa: E402

from qpbench.common.files import write_atomic  # noqa: E402

Series = dict[str, np.ndarray]

#: Two series are "equal to plotting precision" when they differ by at most this fraction of the axis span
#: everywhere: 1/400 of an axis about 3.5 inches (385 pixels at the 110 dpi of :func:`write_figures`) is under a pixel.
PLOT_PRECISION = 1.0 / 400.0
#: Error figures are drawn on log axes, with values floored here (mm).
LOG_FLOOR_MM = 1e-6
#: Distinct colours (Tableau 10, reordered so that neighbours contrast) and line styles, cycled together: the
#: first 20 lines all differ in their (colour, style) pair, the first 10 in colour, and neighbours in both.
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
           "#7f7f7f")
LINESTYLES = ("-", "--", "-.", ":")
#: Status code of a failed (held) tick in the ``status`` series (``qpbench.sim.metrics.STATUS_NAMES``).
FAILED_STATUS = 2
#: The paper's bounds (Sec. V, Figs. 5 and 6): tip error within 5 mm, RCM error within 15 mm.
TIP_BOUND_MM, RCM_BOUND_MM = 5.0, 15.0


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
        "tip_error": np.log10(np.maximum(np.asarray(series["tip_error_mm"], dtype=float), LOG_FLOOR_MM))[:, None],
        "rcm_error": np.log10(np.maximum(np.asarray(series["rcm_error_mm"], dtype=float), LOG_FLOOR_MM))[:, None],
        "mu": np.asarray(series["mu"], dtype=float)[:, None],
        "q": np.rad2deg(np.asarray(series["q"], dtype=float).reshape(len(series["t"]), -1)),
    }


def behaviour_groups(runs: Mapping[str, Series], precision: float = PLOT_PRECISION) -> list[list[str]]:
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
    """Range of each quantity's columns over all runs (0 where none is finite, or where widths differ)."""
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


def _coincide(a: Series, b: Series, ca: dict[str, np.ndarray], cb: dict[str, np.ndarray],
              tolerance: dict[str, np.ndarray]) -> bool:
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


def group_label(members: Sequence[str], kinds: Mapping[str, bool] | None = None, width: int = 44) -> str:
    """Legend entry of a group: its name, or e.g. ``"11 QP solvers, one curve: daqp-native, ..."``, wrapped."""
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
    """Style of the ``index``-th line: colour and line style cycle together; a group is drawn wider, underneath."""
    wide = size > 1
    return {
        "color": PALETTE[index % len(PALETTE)], "ls": LINESTYLES[index % len(LINESTYLES)],
        "lw": 2.8 if wide else 1.4, "alpha": 0.85 if wide else 1.0, "zorder": 2 if wide else 3,
    }


def make_groups(runs: Mapping[str, Series], kinds: Mapping[str, bool] | None = None) -> list[Group]:
    """The :class:`Group` of every distinct behaviour in ``runs``, styled, in the order of ``runs``."""
    return [Group(tuple(members), group_label(members, kinds), line_style(i, len(members)))
            for i, members in enumerate(behaviour_groups(runs))]


def _outside_legend(fig: Figure, handles: list | None = None, labels: list | None = None) -> None:
    """The figure's legend to the right of every axes (constrained layout makes room)."""
    if handles is None:
        handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=8, frameon=False)


# ---------------------------------------------------------------- time figures


def _time_figure(runs: Mapping[str, Series], groups: list[Group], key: str, ylabel: str, title: str,
                 log: bool) -> Figure:
    fig, ax = plt.subplots(figsize=(11, 4.2), layout="constrained")
    for group in groups:
        series = runs[group.name]
        values = np.asarray(series[key], dtype=float)
        ax.plot(series["t"], np.maximum(values, LOG_FLOOR_MM) if log else values, label=group.label, **group.style)
    ax.set(xlabel="time [s]", ylabel=ylabel, title=title)
    if log:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    _outside_legend(fig)
    return fig


def _desired(ax: Axes, x: np.ndarray, y: np.ndarray) -> None:
    """The desired path, on top of every backend: black dashes with a white halo."""
    halo = [path_effects.Stroke(linewidth=3.6, foreground="white"), path_effects.Normal()]
    ax.plot(x, y, color="black", ls=(0, (4, 2)), lw=1.6, zorder=10, label="desired", path_effects=halo)


def trajectory_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 4: tip position against the desired one (drawn on top), per axis and seen from above."""
    fig = plt.figure(figsize=(13, 6), layout="constrained")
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
    _outside_legend(fig, handles[-1:] + handles[:-1], labels[-1:] + labels[:-1])  # "desired" first
    fig.suptitle("Fig. 4 - trajectory tracking")
    return fig


def tip_error_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 5: tip error |E_end| over time."""
    return _time_figure(runs, groups, "tip_error_mm", "tip error [mm]", "Fig. 5 - end-effector error", log=True)


def rcm_error_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 6: RCM error |E_rcm| over time."""
    return _time_figure(runs, groups, "rcm_error_mm", "RCM error [mm]", "Fig. 6 - RCM error", log=True)


def manipulability_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 7: manipulability index mu over time."""
    return _time_figure(runs, groups, "mu", "manipulability mu", "Fig. 7 - manipulability index", log=False)


def joint_figure(runs: Mapping[str, Series], groups: list[Group]) -> Figure:
    """Fig. 8: joint angles, one panel per joint (as many as the recorded q has columns)."""
    nq = np.asarray(next(iter(runs.values()))["q"]).shape[1]
    rows = math.ceil(nq / 2)
    fig, axes = plt.subplots(rows, 2, figsize=(13, 2 * rows), sharex=True, layout="constrained", squeeze=False)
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
    _outside_legend(fig)
    fig.suptitle("Fig. 8 - joint angles")
    return fig


# ---------------------------------------------------------------- latency


def measured_solve_times(series: Series) -> tuple[np.ndarray, int]:
    """Solve times (us) of the ticks the backend solved, and how many ticks were left out.

    Left out: ticks where it failed and the robot held (``status`` failed),
    and ticks without a measured time (NaN or zero ``solve_us``: no instance).
    """
    solve = np.asarray(series["solve_us"], dtype=float)
    keep = np.isfinite(solve) & (solve > 0)
    if "status" in series:
        keep &= np.asarray(series["status"]) != FAILED_STATUS
    return solve[keep], int(solve.size - np.count_nonzero(keep))


def latency_rows(runs: Mapping[str, Series]) -> list[tuple[str, np.ndarray, int, int]]:
    """``(name, measured times, ticks left out, ticks)`` per backend, fastest median first, all-held ones last."""
    rows = [(name, *measured_solve_times(series), len(series["solve_us"])) for name, series in runs.items()]
    return sorted(rows, key=lambda row: np.median(row[1]) if row[1].size else math.inf)


def latency_figure(runs: Mapping[str, Series], groups: list[Group] | None = None) -> Figure:
    """Solve time per tick (log scale), fastest median on top; held or failed ticks left out and counted.

    A backend whose every tick held has no box, only its label.  The box
    spans the quartiles, the whiskers p1-p99; the median is written at the right.
    """
    rows = latency_rows(runs)
    fig, ax = plt.subplots(figsize=(10, 0.42 * len(rows) + 1.6), layout="constrained")
    positions = np.arange(len(rows), 0, -1)
    drawn = [(pos, values) for pos, (_, values, _, _) in zip(positions, rows) if values.size]
    if drawn:
        ax.boxplot([v for _, v in drawn], positions=[p for p, _ in drawn], orientation="horizontal", whis=(1, 99),
                   showfliers=False, widths=0.6, medianprops={"color": "#d62728", "lw": 2})
        for pos, values in drawn:
            p99 = np.percentile(values, 99)
            ax.text(p99 * 1.12, pos, f"{np.median(values):.3g} us", va="center", fontsize=8)
        low, high = min(np.percentile(v, 1) for _, v in drawn), max(np.percentile(v, 99) for _, v in drawn)
        ax.set_xlim(low / 1.5, high * 3.0)
    ax.set_xscale("log")
    labels = []
    for pos, (name, values, left_out, ticks) in zip(positions, rows):
        if not values.size:
            labels.append(f"{name} (all ticks held)")
            ax.text(0.01, pos, "no measured solve: every tick held", transform=ax.get_yaxis_transform(),
                    va="center", fontsize=8, color="#d62728")
        else:
            labels.append(f"{name} ({100 * left_out / ticks:.3g}% of ticks held, left out)" if left_out else name)
    ax.set_yticks(positions, labels)
    ax.set_ylim(0.4, len(rows) + 0.6)
    ax.set(xlabel="solve time per tick [us] (box: quartiles, whiskers: p1-p99, red: median), fastest on top",
           title="Solve latency")
    ax.grid(True, which="both", axis="x", alpha=0.3)
    return fig


# ---------------------------------------------------------------- Pareto


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both coordinates (smaller is better), by increasing x."""
    order = sorted(range(len(points)), key=lambda i: points[i])
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _pareto_axes(ax: Axes, names: list[str], x: list[float], y: list[float], flagged: list[str], ylabel: str) -> None:
    """Points on log axes, the Pareto front joined; ``flagged[i]`` (held ticks) marks a point red."""
    colours = ["#d62728" if f else "#1f77b4" for f in flagged]
    for xi, yi, bad, colour in zip(x, y, flagged, colours):
        ax.plot(xi, yi, "X" if bad else "o", color=colour, ms=7, zorder=3)
    front = pareto_front(list(zip(x, y)))
    ax.step([x[i] for i in front], [y[i] for i in front], where="post", color="grey", lw=1, ls="--", zorder=1)
    ax.set(xscale="log", yscale="log", xlabel="median solve time per tick [us] (held ticks left out)", ylabel=ylabel)
    ax.margins(x=0.12, y=0.25)
    ax.grid(True, which="both", alpha=0.3)
    labels = [f"{name} {f}".strip() for name, f in zip(names, flagged)]
    place_labels(ax, list(zip(x, y)), labels, colours)


#: Label offsets (points) tried in turn by :func:`place_labels`: right of the point, then further up and down.
LABEL_SLOTS = ((6, 3), (6, -12), *((6, sign * (3 + 11 * k)) for k in range(1, 8) for sign in (1, -1)))


def place_labels(ax: Axes, points: Sequence[tuple[float, float]], labels: Sequence[str], colours: Sequence[str],
                 fontsize: float = 7.5) -> None:
    """Label every point without overlaps: each label takes the first free slot of :data:`LABEL_SLOTS`.

    Points are labelled left to right; a slot is free when the label's box
    meets no label placed before and no other point.  A label away from its
    point gets a thin leader line.  The figure is laid out first and the
    axes limits frozen, so that the boxes are where they will be drawn.
    """
    ax.figure.draw_without_rendering()
    ax.set_xlim(ax.get_xlim())
    ax.set_ylim(ax.get_ylim())
    renderer = ax.figure.canvas.get_renderer()
    marks = [_box_around(ax.transData.transform(p), 5.0) for p in points]
    placed: list[Bbox] = []
    for i in sorted(range(len(points)), key=lambda k: points[k]):
        obstacles = placed + marks[:i] + marks[i + 1 :]
        for slot in LABEL_SLOTS:
            box = _label(ax, points[i], labels[i], slot, fontsize).get_window_extent(renderer)
            ax.texts[-1].remove()
            if not any(box.overlaps(other) for other in obstacles):
                break
        else:
            slot = LABEL_SLOTS[0]
        leader = {} if slot in LABEL_SLOTS[:2] else {"arrowprops": {"arrowstyle": "-", "lw": 0.5, "color": "grey"}}
        placed.append(_label(ax, points[i], labels[i], slot, fontsize, color=colours[i], **leader).get_window_extent(renderer))


def _label(ax: Axes, point: tuple[float, float], text: str, slot: tuple[float, float], fontsize: float,
           **kwargs: Any) -> Any:
    """An annotation at ``slot`` points from ``point``, left out of the layout (it stays inside the axes)."""
    annotation = ax.annotate(text, point, xytext=slot, textcoords="offset points", fontsize=fontsize, va="bottom",
                             **kwargs)
    annotation.set_in_layout(False)
    return annotation


def _box_around(xy: np.ndarray, radius: float) -> Bbox:
    return Bbox.from_extents(xy[0] - radius, xy[1] - radius, xy[0] + radius, xy[1] + radius)


def pareto_figure(summaries: Sequence[Mapping[str, Any]], runs: Mapping[str, Series] | None = None) -> Figure:
    """Accuracy against median solve latency, one labelled point per backend, log axes.

    Left: tip RMS [mm]; right: RCM RMS [mm] (summary keys).  Latency is the
    median of :func:`measured_solve_times` where the series is at hand, else
    the summary's ``solve_us_median``.  A backend with failed (held) ticks is
    a red cross; one without a measured time or error is listed below, not drawn.
    """
    runs = runs or {}
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    skipped = []
    names, x, tip, rcm, flagged = [], [], [], [], []
    for s in summaries:
        name = s["backend"]
        latency = _median_latency(s, runs.get(name))
        values = (latency, s.get("tip_rms_mm"), s.get("rcm_rms_mm"))
        if any(v is None or not np.isfinite(v) or v <= 0 for v in values):
            skipped.append(name)
            continue
        names.append(name)
        x.append(latency)
        tip.append(values[1])
        rcm.append(values[2])
        held = s.get("held_ticks", s.get("failures")) or 0
        flagged.append(f"({held} held)" if held else "")
    _pareto_axes(axes[0], names, x, tip, flagged, "tip RMS [mm]")
    _pareto_axes(axes[1], names, x, rcm, flagged, "RCM RMS [mm]")
    axes[0].set_title("tip tracking against speed")
    axes[1].set_title("RCM against speed")
    if skipped:
        fig.supxlabel(f"not drawn (no measured solve time or no error): {', '.join(skipped)}", fontsize=8)
    fig.suptitle("Pareto: accuracy against median solve latency (lower left is better)")
    return fig


def _median_latency(summary: Mapping[str, Any], series: Series | None) -> float | None:
    if series is not None:
        values, _ = measured_solve_times(series)
        return float(np.median(values)) if values.size else None
    return summary.get("solve_us_median")


#: Range of the bench Pareto figure's accuracy axis: residuals and errors are clipped into it.
BENCH_ACCURACY_RANGE = (1e-17, 1e3)


def bench_pareto_figure(aggregate: Sequence[Mapping[str, Any]], mode: str = "warm") -> Figure:
    """Instance benchmark: accuracy against median runtime, one point per backend and preset.

    One column per formulation; rows: primal residual p95 and qdot error p95
    against the reference solution (``qpbench.experiments.bench.aggregate`` keys, clipped
    into :data:`BENCH_ACCURACY_RANGE` for the log axis).  A backend's presets
    ``low``, ``mid``, ``high`` are joined by a line (colour and style per
    backend); the marker tells the preset.
    """
    rows = [r for r in aggregate if r["mode"] == mode]
    formulations = sorted({r["formulation"] for r in rows})
    backends = list(dict.fromkeys(r["backend"] for r in rows))
    markers = dict(zip(dict.fromkeys(r["settings"] for r in rows), "osD^vP*"))
    metrics = (("primal_residual_p95", "primal residual p95"), ("qdot_error_p95", "qdot error p95 [rad/s]"))
    fig, axes = plt.subplots(2, len(formulations), figsize=(5 * len(formulations) + 3, 8), layout="constrained",
                             squeeze=False, sharey="row")
    for col, formulation in enumerate(formulations):
        for row, (key, label) in enumerate(metrics):
            ax = axes[row, col]
            for i, backend in enumerate(backends):
                style = line_style(i)
                points = {r["settings"]: (r["runtime_median_us"], float(np.clip(r[key], *BENCH_ACCURACY_RANGE)))
                          for r in rows if r["formulation"] == formulation and r["backend"] == backend
                          and r.get(key) is not None}
                joined = [points[p] for p in ("low", "mid", "high") if p in points]
                ax.plot([p[0] for p in joined], [p[1] for p in joined], color=style["color"], ls=style["ls"], lw=1,
                        label=backend if col == 0 and row == 0 else None)
                for preset, (x, y) in points.items():
                    ax.plot(x, y, markers[preset], color=style["color"], ms=6)
            ax.set(xscale="log", yscale="log", title=f"{formulation}, {mode}", xlabel="median runtime [us]")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.grid(True, which="both", alpha=0.3)
            if col == 0:
                ax.set_ylabel(f"{label}\n(clipped to {BENCH_ACCURACY_RANGE[0]:g}..{BENCH_ACCURACY_RANGE[1]:g})")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles += [plt.Line2D([], [], marker=m, color="grey", ls="none") for m in markers.values()]
    labels += [f"preset {p}" for p in markers]
    _outside_legend(fig, handles, labels)
    fig.suptitle("Instance benchmark: accuracy against median runtime per preset, lines join low, mid, high "
                 "(lower left is better)")
    return fig


# ---------------------------------------------------------------- stress


def stress_figure(scenarios: Mapping[str, Sequence[Mapping[str, Any]]]) -> Figure:
    """One row per scenario: RCM max and tip max (mm, log) and held ticks, one dot per backend.

    ``scenarios`` maps a title to the summaries of a compare folder.  The
    safety thresholds (``rcm_safety_mm``, ``tip_safety_mm`` of the summaries,
    else the paper's 15 mm and 5 mm) are dashed lines; a dot beyond its
    threshold, or with held ticks (``held_ticks`` where the summary has it,
    else ``failures``), is red.  Backends keep one row order in every panel.
    """
    names = list(dict.fromkeys(s["backend"] for rows in scenarios.values() for s in rows))
    ypos = {name: len(names) - i for i, name in enumerate(names)}
    first = next((s for rows in scenarios.values() for s in rows), {})
    rcm_mm, tip_mm = first.get("rcm_safety_mm", RCM_BOUND_MM), first.get("tip_safety_mm", TIP_BOUND_MM)
    metrics = (("rcm_max_mm", "RCM max [mm]", rcm_mm), ("tip_max_mm", "tip max [mm]", tip_mm),
               ("held_ticks", "held ticks", None))
    fig, axes = plt.subplots(len(scenarios), 3, figsize=(13, 0.3 * len(names) * len(scenarios) + 1.5),
                             layout="constrained", squeeze=False, sharey=True)
    for row, (title, summaries) in enumerate(scenarios.items()):
        for col, (key, label, bound) in enumerate(metrics):
            ax = axes[row, col]
            values = {s["backend"]: _stress_value(s, key) for s in summaries}
            values = {name: v for name, v in values.items() if v is not None}
            for name, value in values.items():
                bad = value > bound if bound is not None else value > 0
                ax.plot(value, ypos[name], "o", color="#d62728" if bad else "#2ca02c", ms=6)
                if bound is None and value > 0:
                    ax.annotate(f"{value:.0f}", (value, ypos[name]), xytext=(-6, 0), textcoords="offset points",
                                ha="right", va="center", fontsize=7)
            if bound is not None:
                ax.axvline(bound, color="black", ls="--", lw=1)
                span = [*values.values(), bound]
                ax.set_xscale("log")
                ax.set_xlim(min(span) / 3, max(span) * 3)
                ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_title(f"{title}: {label}", fontsize=9)
            ax.grid(True, which="both", axis="x", alpha=0.3)
            ax.set_yticks(list(ypos.values()), list(ypos))
    fig.suptitle(f"Stress scenarios: RCM and tip maxima (dashed: the thresholds {rcm_mm:g} mm and {tip_mm:g} mm) "
                 "and held ticks")
    return fig


def _stress_value(summary: Mapping[str, Any], key: str) -> float | None:
    """A stress-figure value: ``held_ticks`` falls back on ``failures``; errors are floored for the log axis."""
    if key == "held_ticks":
        return summary.get("held_ticks", summary.get("failures"))
    value = summary.get(key)
    return None if value is None else max(value, LOG_FLOOR_MM)


def read_summaries(folder: Path) -> tuple[str, list[dict[str, Any]]]:
    """Title (problem and formulation from ``config.json``) and summaries of a compare folder."""
    folder = Path(folder)
    config = json.loads((folder / "config.json").read_text()) if (folder / "config.json").exists() else {}
    title = f"{config.get('problem', folder.name)} ({config.get('formulation', '?')})"
    return title, json.loads((folder / "summary.json").read_text())


def write_stress_figure(path: Path, folders: Sequence[Path]) -> Path:
    """:func:`stress_figure` of several compare folders (one per scenario), saved to ``path``."""
    scenarios = dict(read_summaries(folder) for folder in folders)
    save(stress_figure(scenarios), Path(path))
    return Path(path)


# ---------------------------------------------------------------- files


FIGURES: dict[str, Callable[[Mapping[str, Series], list[Group]], Figure]] = {
    "fig4_trajectory.png": trajectory_figure,
    "fig5_tip_error.png": tip_error_figure,
    "fig6_rcm_error.png": rcm_error_figure,
    "fig7_manipulability.png": manipulability_figure,
    "fig8_joint_angles.png": joint_figure,
    "latency.png": latency_figure,
}
#: The Pareto figure of a compare folder, written when the summaries are given.
PARETO = "pareto.png"


def save(fig: Figure, path: Path, dpi: int = 110) -> None:
    """Save ``fig`` as PNG, atomically, and close it."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    write_atomic(path, buffer.getvalue())


def write_figures(out: Path, runs: Mapping[str, Series], summaries: Sequence[Mapping[str, Any]] | None = None,
                  kinds: Mapping[str, bool] | None = None) -> list[Path]:
    """Render every figure of :data:`FIGURES` into ``out`` (and :data:`PARETO` with ``summaries``); the paths.

    ``kinds`` (``name -> is_qp``, default: from the registry) names the groups' kinds in the legends.
    """
    groups = make_groups(runs, backend_kinds(runs) if kinds is None else kinds)
    paths = []
    for filename, make in FIGURES.items():
        save(make(runs, groups), out / filename)
        paths.append(out / filename)
    if summaries:
        save(pareto_figure(summaries, runs), out / PARETO)
        paths.append(out / PARETO)
    return paths


def write_bench_figures(out: Path) -> list[Path]:
    """The Pareto figure of an instance-benchmark folder (from its ``aggregate.json``)."""
    aggregate = json.loads((Path(out) / "aggregate.json").read_text())
    save(bench_pareto_figure(aggregate), Path(out) / PARETO)
    return [Path(out) / PARETO]
