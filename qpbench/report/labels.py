"""Labels of scattered points that do not overlap, placed by adjustText and checked.

:func:`label_points` labels the points of an axes (the Pareto figures):
no two labels overlap, none covers another point, every one stays inside
the axes (:func:`label_clashes` measures it in renderer extents).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text
from matplotlib.transforms import Bbox


#: Iterations of adjustText's label placement (a bound, not a time: the figure is reproducible).
LABEL_ITERATIONS = 500
#: adjustText's settings tried in turn by :func:`label_points` until no label clashes
#: (:func:`label_clashes`): wider boxes, stronger repulsion, a weaker pull to the point.
LABEL_ATTEMPTS: tuple[dict[str, Any], ...] = (
    {"expand": (1.2, 1.6), "force_text": (0.2, 0.5), "prevent_crossings": False},
    {"expand": (1.1, 2.4), "force_text": (0.2, 1.0), "prevent_crossings": False},
    {
        "expand": (1.2, 3.0),
        "force_text": (0.3, 1.2),
        "force_pull": (0.002, 0.002),
        "prevent_crossings": False,
    },
    {"expand": (1.2, 1.8), "force_text": (0.3, 0.6)},
)
#: Half the size of a Pareto point's marker (points): a label must not cover another point.
MARKER_RADIUS_PT = 3.5


def label_points(
    ax: Axes,
    points: Sequence[tuple[float, float]],
    labels: Sequence[str],
    colours: Sequence[str],
    fontsize: float = 7.5,
) -> list[Text]:
    """Label every point with adjustText.

    No two labels overlap, none covers another point, all stay inside the axes.

    The figure is laid out first and the axes limits frozen, so that the
    labels are placed where they will be drawn; labels stay out of the
    layout.  Each of :data:`LABEL_ATTEMPTS` is tried until
    :func:`label_clashes` finds none (else the one with the fewest is kept).
    A label moved away from its point gets a thin grey leader.
    """
    fig = cast(Figure, ax.figure)  # a figure of figures.subplots: its own Agg canvas
    fig.draw_without_rendering()
    _widen(ax)  # room for the labels of the outermost points, inside the axes
    best: tuple[tuple[int, int], dict[str, Any]] | None = None
    for settings in LABEL_ATTEMPTS if points else ():
        texts, arrows = _adjusted_labels(ax, points, labels, colours, fontsize, settings)
        clashes = label_clashes(ax, texts, points)
        for artist in (*texts, *arrows):
            artist.remove()
        if best is None or clashes < best[0]:
            best = (clashes, settings)
        if clashes == (0, 0):
            break
    if best is None:
        return []
    return _adjusted_labels(ax, points, labels, colours, fontsize, best[1])[0]


def _widen(ax: Axes, pad_x: float = 0.1, pad_y: float = 0.04) -> None:
    """Freeze the axes limits, widened by ``pad_x``, ``pad_y`` of the axes (any scale).

    A linear axis from zero or above keeps its lower limit (a linear axis of
    a positive quantity starts at zero: :func:`qpbench.report.axes.scale_axis`).
    """
    x_lo, y_lo = ax.get_xlim()[0], ax.get_ylim()[0]
    corners = ax.transAxes.transform([(-pad_x, -pad_y), (1 + pad_x, 1 + pad_y)])
    (x0, y0), (x1, y1) = ax.transData.inverted().transform(corners)
    keep_x = ax.get_xscale() == "linear" and x_lo >= 0
    keep_y = ax.get_yscale() == "linear" and y_lo >= 0
    ax.set_xlim(x_lo if keep_x else x0, x1)
    ax.set_ylim(y_lo if keep_y else y0, y1)


def _adjusted_labels(
    ax: Axes,
    points: Sequence[tuple[float, float]],
    labels: Sequence[str],
    colours: Sequence[str],
    fontsize: float,
    settings: Mapping[str, Any],
) -> tuple[list[Text], list[Any]]:
    """The labels at their points, moved apart by ``adjust_text`` with ``settings``; the leaders."""
    from adjustText import adjust_text  # imports pyplot: only when a Pareto figure is drawn

    texts = [
        ax.text(x, y, label, fontsize=fontsize, color=colour)
        for (x, y), label, colour in zip(points, labels, colours)
    ]
    for text in texts:
        text.set_in_layout(False)
    _, arrows = adjust_text(
        texts,
        x=[p[0] for p in points],
        y=[p[1] for p in points],
        objects=_marker_boxes(ax, points),
        ax=ax,
        iter_lim=LABEL_ITERATIONS,
        ensure_inside_axes=True,
        arrowprops={"arrowstyle": "-", "lw": 0.5, "color": "grey"},
        **settings,
    )
    return texts, arrows


def label_clashes(
    ax: Axes, texts: Sequence[Text], points: Sequence[tuple[float, float]], slack: float = 0.5
) -> tuple[int, int]:
    """``(overlaps, covered)`` in renderer extents: pairs of labels that overlap plus labels out
    of the axes (by more than ``slack`` pixels), and labels over another label's point (its
    marker, :data:`MARKER_RADIUS_PT`)."""
    renderer = cast(FigureCanvasAgg, ax.figure.canvas).get_renderer()  # figures.subplots' canvas
    boxes = [text.get_window_extent(renderer) for text in texts]
    inside = ax.get_window_extent(renderer).padded(slack)
    overlaps = sum(b.overlaps(c) for i, b in enumerate(boxes) for c in boxes[i + 1 :])
    outside = sum(not _contains(inside, b) for b in boxes)
    marks = _marker_boxes(ax, points)
    covered = sum(b.overlaps(m) for i, b in enumerate(boxes) for j, m in enumerate(marks) if i != j)
    return int(overlaps + outside), int(covered)


def _marker_boxes(ax: Axes, points: Sequence[tuple[float, float]]) -> list[Bbox]:
    """The display boxes of the points' markers (:data:`MARKER_RADIUS_PT`)."""
    radius = MARKER_RADIUS_PT * cast(Figure, ax.figure).dpi / 72.0
    centres = ax.transData.transform(np.asarray(points, dtype=float).reshape(-1, 2))
    return [Bbox.from_extents(x - radius, y - radius, x + radius, y + radius) for x, y in centres]


def _contains(outer: Bbox, inner: Bbox) -> bool:
    """Whether ``inner`` lies within ``outer``."""
    horizontal = outer.x0 <= inner.x0 and inner.x1 <= outer.x1
    return bool(horizontal and outer.y0 <= inner.y0 and inner.y1 <= outer.y1)
