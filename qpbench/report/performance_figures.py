"""Figures that rank the backends by speed.

Solve-latency distributions and accuracy against latency (Pareto).

:func:`latency_figure` (a comparison's solve times per backend),
:func:`pareto_figure` (tip and RCM accuracy against median solve latency)
and :func:`bench_pareto_figure` (the same for an instance benchmark).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import matplotlib.ticker
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import Bbox

from qpbench.report.figures import (
    FAILED_STATUS,
    Group,
    Series,
    line_style,
    outside_legend,
    subplots,
)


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
    """``(name, measured times, ticks left out, ticks)`` per backend.

    Fastest median first, all-held ones last.
    """
    rows = [
        (name, *measured_solve_times(series), len(series["solve_us"]))
        for name, series in runs.items()
    ]
    return sorted(rows, key=lambda row: np.median(row[1]) if row[1].size else math.inf)


def latency_figure(runs: Mapping[str, Series], groups: list[Group] | None = None) -> Figure:
    """Solve time per tick (log scale), fastest median on top.

    Held or failed ticks left out and counted.

    A backend whose every tick held has no box, only its label.  The box
    spans the quartiles, the whiskers p1-p99; the median is written at the right.
    """
    rows = latency_rows(runs)
    fig, ax = subplots(figsize=(10, 0.42 * len(rows) + 1.6), layout="constrained")
    positions = np.arange(len(rows), 0, -1)
    drawn = [(pos, values) for pos, (_, values, _, _) in zip(positions, rows) if values.size]
    if drawn:
        ax.boxplot(
            [v for _, v in drawn],
            positions=[p for p, _ in drawn],
            orientation="horizontal",
            whis=(1, 99),
            showfliers=False,
            widths=0.6,
            medianprops={"color": "#d62728", "lw": 2},
        )
        for pos, values in drawn:
            p99 = np.percentile(values, 99)
            ax.text(p99 * 1.12, pos, f"{np.median(values):.3g} us", va="center", fontsize=8)
        low, high = (
            min(np.percentile(v, 1) for _, v in drawn),
            max(np.percentile(v, 99) for _, v in drawn),
        )
        ax.set_xlim(low / 1.5, high * 3.0)
    ax.set_xscale("log")
    labels = []
    for pos, (name, values, left_out, ticks) in zip(positions, rows):
        if not values.size:
            labels.append(f"{name} (all ticks held)")
            ax.text(
                0.01,
                pos,
                "no measured solve: every tick held",
                transform=ax.get_yaxis_transform(),
                va="center",
                fontsize=8,
                color="#d62728",
            )
        else:
            labels.append(
                f"{name} ({100 * left_out / ticks:.3g}% of ticks held, left out)"
                if left_out
                else name
            )
    ax.set_yticks(positions, labels)
    ax.set_ylim(0.4, len(rows) + 0.6)
    ax.set(
        xlabel=(
            "solve time per tick [us] (box: quartiles, whiskers: p1-p99, red: median), fastest on "
            "top"
        ),
        title="Solve latency",
    )
    ax.grid(True, which="both", axis="x", alpha=0.3)
    return fig


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both coordinates, by increasing x.

    Smaller is better.
    """
    order = sorted(range(len(points)), key=lambda i: points[i])
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _pareto_axes(
    ax: Axes, names: list[str], x: list[float], y: list[float], flagged: list[str], ylabel: str
) -> None:
    """Points on log axes, the Pareto front joined.

    ``flagged[i]`` (held ticks) marks a point red.
    """
    colours = ["#d62728" if f else "#1f77b4" for f in flagged]
    for xi, yi, bad, colour in zip(x, y, flagged, colours):
        ax.plot(xi, yi, "X" if bad else "o", color=colour, ms=7, zorder=3)
    front = pareto_front(list(zip(x, y)))
    ax.step(
        [x[i] for i in front],
        [y[i] for i in front],
        where="post",
        color="grey",
        lw=1,
        ls="--",
        zorder=1,
    )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="median solve time per tick [us] (held ticks left out)",
        ylabel=ylabel,
    )
    ax.margins(x=0.12, y=0.25)
    ax.grid(True, which="both", alpha=0.3)
    labels = [f"{name} {f}".strip() for name, f in zip(names, flagged)]
    place_labels(ax, list(zip(x, y)), labels, colours)


#: Label offsets (points) tried in turn by :func:`place_labels`: right of the point, then further up
#: and down.
LABEL_SLOTS = (
    (6, 3),
    (6, -12),
    *((6, sign * (3 + 11 * k)) for k in range(1, 8) for sign in (1, -1)),
)


def place_labels(
    ax: Axes,
    points: Sequence[tuple[float, float]],
    labels: Sequence[str],
    colours: Sequence[str],
    fontsize: float = 7.5,
) -> None:
    """Label every point without overlaps.

    Each label takes the first free slot of :data:`LABEL_SLOTS`.

    Points are labelled left to right; a slot is free when the label's box
    meets no label placed before and no other point.  A label away from its
    point gets a thin leader line.  The figure is laid out first and the
    axes limits frozen, so that the boxes are where they will be drawn.
    """
    fig = cast(Figure, ax.figure)  # a figure of figures.subplots: its own Agg canvas
    fig.draw_without_rendering()
    ax.set_xlim(ax.get_xlim())
    ax.set_ylim(ax.get_ylim())
    renderer = cast(FigureCanvasAgg, fig.canvas).get_renderer()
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
        leader = (
            {}
            if slot in LABEL_SLOTS[:2]
            else {"arrowprops": {"arrowstyle": "-", "lw": 0.5, "color": "grey"}}
        )
        placed.append(
            _label(
                ax, points[i], labels[i], slot, fontsize, color=colours[i], **leader
            ).get_window_extent(renderer)
        )


def _label(
    ax: Axes,
    point: tuple[float, float],
    text: str,
    slot: tuple[float, float],
    fontsize: float,
    **kwargs: Any,
) -> Any:
    """An annotation at ``slot`` points from ``point``, left out of the layout.

    It stays inside the axes.
    """
    annotation = ax.annotate(
        text,
        point,
        xytext=slot,
        textcoords="offset points",
        fontsize=fontsize,
        va="bottom",
        **kwargs,
    )
    annotation.set_in_layout(False)
    return annotation


def _box_around(xy: np.ndarray, radius: float) -> Bbox:
    return Bbox.from_extents(xy[0] - radius, xy[1] - radius, xy[0] + radius, xy[1] + radius)


def pareto_figure(
    summaries: Sequence[Mapping[str, Any]], runs: Mapping[str, Series] | None = None
) -> Figure:
    """Accuracy against median solve latency, one labelled point per backend, log axes.

    Left: tip RMS [mm]; right: RCM RMS [mm] (summary keys).  Latency is the
    median of :func:`measured_solve_times` where the series is at hand, else
    the summary's ``solve_us_median``.  A backend with failed (held) ticks is
    a red cross; one without a measured time or error is listed below, not drawn.
    """
    runs = runs or {}
    fig, axes = subplots(1, 2, figsize=(12, 5), layout="constrained")
    skipped = []
    names, x, tip, rcm, flagged = [], [], [], [], []
    for s in summaries:
        name = s["backend"]
        latency = _median_latency(s, runs.get(name))
        tip_rms, rcm_rms = s.get("tip_rms_mm"), s.get("rcm_rms_mm")
        if (
            latency is None
            or tip_rms is None
            or rcm_rms is None
            or any(not np.isfinite(v) or v <= 0 for v in (latency, tip_rms, rcm_rms))
        ):
            skipped.append(name)
            continue
        names.append(name)
        x.append(latency)
        tip.append(tip_rms)
        rcm.append(rcm_rms)
        held = s.get("held_ticks", s.get("failures")) or 0
        flagged.append(f"({held} held)" if held else "")
    _pareto_axes(axes[0], names, x, tip, flagged, "tip RMS [mm]")
    _pareto_axes(axes[1], names, x, rcm, flagged, "RCM RMS [mm]")
    axes[0].set_title("tip tracking against speed")
    axes[1].set_title("RCM against speed")
    if skipped:
        fig.supxlabel(
            f"not drawn (no measured solve time or no error): {', '.join(skipped)}", fontsize=8
        )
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
    markers = dict(zip(dict.fromkeys(r["preset"] for r in rows), "osD^vP*"))
    metrics = (
        ("primal_residual_p95", "primal residual p95"),
        ("qdot_error_p95", "qdot error p95 [rad/s]"),
    )
    fig, axes = subplots(
        2,
        len(formulations),
        figsize=(5 * len(formulations) + 3, 8),
        layout="constrained",
        squeeze=False,
        sharey="row",
    )
    for col, formulation in enumerate(formulations):
        for row, (key, label) in enumerate(metrics):
            ax = axes[row, col]
            for i, backend in enumerate(backends):
                style = line_style(i)
                points = {
                    r["preset"]: (
                        r["runtime_median_us"],
                        float(np.clip(r[key], *BENCH_ACCURACY_RANGE)),
                    )
                    for r in rows
                    if r["formulation"] == formulation
                    and r["backend"] == backend
                    and r.get(key) is not None
                }
                joined = [points[p] for p in ("low", "mid", "high") if p in points]
                ax.plot(
                    [p[0] for p in joined],
                    [p[1] for p in joined],
                    color=style["color"],
                    ls=style["ls"],
                    lw=1,
                    label=backend if col == 0 and row == 0 else None,
                )
                for preset, (x, y) in points.items():
                    ax.plot(x, y, markers[preset], color=style["color"], ms=6)
            ax.set(
                xscale="log",
                yscale="log",
                title=f"{formulation}, {mode}",
                xlabel="median runtime [us]",
            )
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.grid(True, which="both", alpha=0.3)
            if col == 0:
                ax.set_ylabel(
                    f"{label}\n(clipped to "
                    f"{BENCH_ACCURACY_RANGE[0]:g}..{BENCH_ACCURACY_RANGE[1]:g})"
                )
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles += [Line2D([], [], marker=m, color="grey", ls="none") for m in markers.values()]
    labels += [f"preset {p}" for p in markers]
    outside_legend(fig, handles, labels)
    fig.suptitle(
        "Instance benchmark: accuracy against median runtime per preset, lines join low, mid, high "
        "(lower left is better)"
    )
    return fig
