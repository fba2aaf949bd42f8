"""Figures that rank the backends by speed.

Solve latency and accuracy against latency (Pareto).

:func:`latency_figure` (a comparison's solve times per backend),
:func:`pareto_figure` (tip and RCM accuracy against median solve latency)
and :func:`bench_pareto_figure` (the same for an instance benchmark).  The
latencies are the run summaries' (``solve_us_*``, from every solved tick,
``docs/harness.md``), never the stored 1-in-N series, so that a figure and
the table beside it give the same numbers.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.ticker
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from qpbench.report.axes import explain_empty, scale_axis
from qpbench.report.figures import line_style, outside_legend, subplots
from qpbench.report.labels import MARKER_SIZE_PT, label_points
from qpbench.report.tables import TABLE_COLUMNS, table_cell

#: The summary keys :func:`latency_figure` draws: median, p95, p99 and max solve time (us).
LATENCY_KEYS = ("solve_us_median", "solve_us_p95", "solve_us_p99", "solve_us_max")
#: Format of the median written on the figure: the table's (``solve med [us]``).
MEDIAN_FORMAT = {key: fmt for key, _, fmt in TABLE_COLUMNS}["solve_us_median"]


def held_ticks(summary: Mapping[str, Any]) -> int:
    """Ticks where the backend failed and the robot held (``held_ticks``, else ``failures``)."""
    return int(summary.get("held_ticks", summary.get("failures")) or 0)


def measured_median(summary: Mapping[str, Any]) -> float | None:
    """The summary's median solve time (us), None where no solve was measured (a median of 0:
    a summary written before held ticks were left out of the times)."""
    median = summary.get("solve_us_median")
    return median if median is not None and median > 0 else None


def latency_rows(summaries: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The summaries by median solve time, fastest first; those without one (all held) last."""
    return sorted(summaries, key=lambda s: measured_median(s) or math.inf)


def latency_label(summary: Mapping[str, Any]) -> str:
    """The row label: the backend, and the share of its ticks held (left out of the times)."""
    name, held, ticks = summary["backend"], held_ticks(summary), summary.get("ticks")
    if measured_median(summary) is None:
        return f"{name} ({'all ticks held' if ticks and held >= ticks else 'no measured solve'})"
    if held and ticks:
        return f"{name} ({held_share(held, ticks)}% of ticks held, left out)"
    return name


def held_share(held: int, ticks: int) -> str:
    """``100 held / ticks`` to 3 significant digits, more where a part would read 100."""
    digits, share = 3, 100.0 * held / ticks
    while held < ticks and float(f"{share:.{digits}g}") >= 100.0:
        digits += 1
    return f"{share:.{digits}g}"


def latency_figure(summaries: Sequence[Mapping[str, Any]]) -> Figure:
    """Solve time per tick from the run summaries, fastest median on top.

    Per backend (:data:`LATENCY_KEYS`, every solved tick): a red tick at the
    median, a thick bar to p95, a thin line to p99, a cross at the maximum;
    the median is written at the right in the table's format.  Held ticks
    have no solve time: they are counted in the label; a backend whose
    every tick held has no bar and says so.  Log axis where the times span
    a decade, else linear from zero.
    """
    rows = latency_rows(summaries)
    fig, ax = subplots(figsize=(10, 0.42 * len(rows) + 1.9), layout="constrained")
    positions = np.arange(len(rows), 0, -1)
    for pos, summary in zip(positions, rows):
        _latency_row(ax, float(pos), summary)
    values = [float(s[k]) for s in rows if measured_median(s) for k in LATENCY_KEYS if s.get(k)]
    if scale_axis(ax, "x", values):
        ax.set_xlim(min(values) / 1.5, max(values) * 1.5)
    if not values:
        explain_empty(ax, "no measured solve: every tick of every run held")
    ax.text(1.01, 1.0, "median [us]", transform=ax.transAxes, va="bottom", fontsize=8)
    ax.set_yticks(positions, [latency_label(s) for s in rows])
    ax.set_ylim(0.4, len(rows) + 0.6)
    ax.set(
        xlabel="solve time per tick [us], every solved tick, fastest on top",
        title="Solve latency",
    )
    ax.grid(True, which="both", axis="x", alpha=0.3)
    fig.legend(
        handles=_latency_legend(), loc="outside lower center", ncols=4, fontsize=8, frameon=False
    )
    return fig


def _latency_row(ax: Axes, pos: float, summary: Mapping[str, Any]) -> None:
    """One backend's median, p95, p99 and max at height ``pos``, its median written at the right."""
    median, p95, p99, worst = measured_median(summary), *(summary.get(k) for k in LATENCY_KEYS[1:])
    if median is None:
        ax.text(
            0.01,
            pos,
            "no measured solve",
            transform=ax.get_yaxis_transform(),
            va="center",
            fontsize=8,
            color="#d62728",
        )
        return
    if p95 is not None:
        ax.plot([median, p95], [pos, pos], color="#9ecae1", lw=7, solid_capstyle="butt")
    if p99 is not None:
        ax.plot([p95 or median, p99], [pos, pos], color="#3182bd", lw=1.5)
    if worst is not None:
        ax.plot(worst, pos, "x", color="#555555", ms=5)
    ax.plot(median, pos, "|", color="#d62728", ms=14, mew=2.5)
    text = table_cell(dict(summary), "solve_us_median", MEDIAN_FORMAT)
    ax.text(1.01, pos, text, transform=ax.get_yaxis_transform(), va="center", fontsize=8)


def _latency_legend() -> list[Line2D]:
    """What the marks of :func:`latency_figure` are."""
    return [
        Line2D([], [], color="#d62728", marker="|", ls="none", ms=10, mew=2.5, label="median"),
        Line2D([], [], color="#9ecae1", lw=7, label="median to p95"),
        Line2D([], [], color="#3182bd", lw=1.5, label="p95 to p99"),
        Line2D([], [], color="#555555", marker="x", ls="none", label="max"),
    ]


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
    """Points and the Pareto front joined.

    ``flagged[i]`` (held ticks) marks a point red.  Each axis is log where its values span a
    decade (:func:`scale_axis`).
    """
    colours = _pareto_colours(flagged)
    for xi, yi, bad, colour in zip(x, y, flagged, colours):
        ax.plot(xi, yi, "X" if bad else "o", color=colour, ms=MARKER_SIZE_PT, zorder=3)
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
    ax.set(xlabel="median solve time per tick [us] (held ticks left out)", ylabel=ylabel)
    ax.margins(x=0.15, y=0.25)
    scale_axis(ax, "x", x, headroom=1.3)
    scale_axis(ax, "y", y, headroom=1.3)
    ax.grid(True, which="both", alpha=0.3)
    if not names:
        explain_empty(ax, "no backend to draw: none has a measured solve time and an error")


def _pareto_colours(flagged: Sequence[str]) -> list[str]:
    """Red for a backend with held ticks, blue for the others."""
    return ["#d62728" if f else "#1f77b4" for f in flagged]


def pareto_figure(summaries: Sequence[Mapping[str, Any]]) -> Figure:
    """Accuracy against median solve latency, one labelled point per backend.

    Left: tip RMS [mm]; right: RCM RMS [mm]; latency: the summary's
    ``solve_us_median`` (every solved tick, the table's number).  A backend
    with held ticks is a red cross; one without a measured time or error is
    listed below, not drawn.  Log axes where the values span a decade.
    """
    fig, axes = subplots(1, 2, figsize=(12, 5), layout="constrained")
    skipped, names, flagged = [], [], []
    x: list[float] = []
    tip: list[float] = []
    rcm: list[float] = []
    for s in summaries:
        keys = ("solve_us_median", "tip_rms_mm", "rcm_rms_mm")
        values = [math.nan if s.get(k) is None else float(s[k]) for k in keys]
        if not all(np.isfinite(v) and v > 0 for v in values):
            skipped.append(s["backend"])
            continue
        names.append(s["backend"])
        for column, value in zip((x, tip, rcm), values):
            column.append(value)
        held = held_ticks(s)
        flagged.append(f"({held} held)" if held else "")
    axes[0].set_title("tip tracking against speed")
    axes[1].set_title("RCM against speed")
    _pareto_axes(axes[0], names, x, tip, flagged, "tip RMS [mm]")
    _pareto_axes(axes[1], names, x, rcm, flagged, "RCM RMS [mm]")
    if skipped:
        fig.supxlabel(
            f"not drawn (no measured solve time or no error): {', '.join(skipped)}", fontsize=8
        )
    fig.suptitle("Pareto: accuracy against median solve latency (lower left is better)")
    labels = [f"{name} {f}".strip() for name, f in zip(names, flagged)]
    for ax, y in zip(axes, (tip, rcm)):  # last: the layout is final
        label_points(ax, list(zip(x, y)), labels, _pareto_colours(flagged))
    return fig


#: Range of the bench Pareto figure's accuracy axis: residuals and errors are clipped into it.
BENCH_ACCURACY_RANGE = (1e-17, 1e3)


def bench_pareto_figure(aggregate: Sequence[Mapping[str, Any]], mode: str = "warm") -> Figure:
    """Instance benchmark: accuracy against median runtime, one point per backend and preset.

    One column per formulation; rows: primal residual p95 and qdot error p95
    against the reference solution (``qpbench.experiments.bench_stats.aggregate`` keys,
    clipped into :data:`BENCH_ACCURACY_RANGE`) against the median runtime of
    the successful solves.  A backend's presets ``low``, ``mid``, ``high``
    are joined by a line (colour and style per backend); the marker tells the
    preset.  What is not drawn is counted under each panel, an empty panel
    says why; log axes where the values span a decade (the accuracy axis
    is shared by a row).
    """
    rows = [r for r in aggregate if r["mode"] == mode]
    formulations = sorted({r["formulation"] for r in rows})
    backends = list(dict.fromkeys(r["backend"] for r in rows))
    markers = dict(zip(dict.fromkeys(r["preset"] for r in rows), "osD^vP*"))
    fig, axes = subplots(
        2,
        len(formulations),
        figsize=(5 * len(formulations) + 3, 8.6),
        layout="constrained",
        squeeze=False,
        sharey="row",
    )
    for row, (key, label) in enumerate(BENCH_METRICS):
        accuracy = []
        for col, formulation in enumerate(formulations):
            mine = [r for r in rows if r["formulation"] == formulation]
            accuracy += _bench_panel(axes[row, col], mine, backends, markers, key)
            axes[row, col].set_title(f"{formulation}, {mode}")
        axes[row, 0].set_ylabel(
            f"{label}\n(clipped to {BENCH_ACCURACY_RANGE[0]:g}..{BENCH_ACCURACY_RANGE[1]:g})"
        )
        scale_axis(axes[row, 0], "y", accuracy, headroom=1.2)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles += [Line2D([], [], marker=m, color="grey", ls="none") for m in markers.values()]
    labels += [f"preset {p}" for p in markers]
    outside_legend(fig, handles, labels)
    fig.suptitle(
        "Instance benchmark: accuracy against median runtime per preset, lines join low, mid, high "
        "(lower left is better)"
    )
    return fig


#: The rows of :func:`bench_pareto_figure`: (aggregate key, axis label).
BENCH_METRICS = (
    ("primal_residual_p95", "primal residual p95"),
    ("qdot_error_p95", "qdot error p95 [rad/s]"),
)


def _bench_panel(
    ax: Axes,
    rows: Sequence[Mapping[str, Any]],
    backends: Sequence[str],
    markers: Mapping[str, str],
    key: str,
) -> list[float]:
    """One formulation's points of ``key`` against runtime; returns the accuracies drawn."""
    drawn = [r for r in rows if _bench_missing(r, key) is None]
    for i, backend in enumerate(backends):
        style = line_style(i)
        points = {r["preset"]: _bench_point(r, key) for r in drawn if r["backend"] == backend}
        joined = [points[p] for p in ("low", "mid", "high") if p in points]
        ax.plot(
            [p[0] for p in joined],
            [p[1] for p in joined],
            color=style["color"],
            ls=style["ls"],
            lw=1,
            label=backend,
        )
        for preset, (x, y) in points.items():
            ax.plot(x, y, markers[preset], color=style["color"], ms=6)
    runtimes = [_bench_point(r, key)[0] for r in drawn]
    if scale_axis(ax, "x", runtimes, headroom=1.2):
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.grid(True, which="both", alpha=0.3)
    missing = [(r, _bench_missing(r, key)) for r in rows if _bench_missing(r, key)]
    ax.set_xlabel("median runtime [us], successful solves\n" + _not_drawn(missing, len(rows)))
    if not drawn:
        explain_empty(ax, "nothing to draw: " + _not_drawn(missing, len(rows)))
    return [_bench_point(r, key)[1] for r in drawn]


def _bench_point(row: Mapping[str, Any], key: str) -> tuple[float, float]:
    """(median runtime, ``key`` clipped into :data:`BENCH_ACCURACY_RANGE`) of an aggregate row."""
    return row["runtime_median_us"], float(np.clip(row[key], *BENCH_ACCURACY_RANGE))


def _bench_missing(row: Mapping[str, Any], key: str) -> str | None:
    """Why an aggregate row has no point in the panel of ``key``; None if it has one."""
    if row.get("runtime_median_us") is None:
        return "no successful solve"
    value = row.get(key)
    if value is None or not math.isfinite(value):
        return "p95 undefined (over 5 % of solves without a value)"
    return None


def _not_drawn(missing: Sequence[tuple[Mapping[str, Any], str | None]], total: int) -> str:
    """``not drawn: ...``: the (backend, preset) left out and why, named where they are few."""
    if not missing:
        return f"all {total} drawn"
    if len(missing) <= 3:
        names = ", ".join(f"{r['backend']} {r['preset']} ({why})" for r, why in missing)
        return textwrap.fill(f"not drawn: {names}", 60)
    reasons: dict[str | None, int] = {}
    for _, why in missing:
        reasons[why] = reasons.get(why, 0) + 1
    counts = ", ".join(f"{n} {why}" for why, n in reasons.items())
    return textwrap.fill(f"not drawn: {len(missing)} of {total}: {counts}", 60)
