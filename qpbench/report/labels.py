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
from matplotlib.patches import FancyArrowPatch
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
#: How far (pixels) every label stays inside the axes' spines.
LABEL_MARGIN_PX = 2.0
#: How far the axes are widened for the labels of the outermost points (a fraction of the axes
#: on each side of x, 1/2.5 of it on y), tried in turn with each of :data:`LABEL_ATTEMPTS`.
LABEL_PADS = (0.1, 0.2, 0.3, 0.45)
#: The size (diameter, points) of a labelled point's marker, as the Pareto figures draw it.
MARKER_SIZE_PT = 6.0
#: How close (points) a label may come to another point's marker: none covers or touches one.
MARKER_RADIUS_PT = MARKER_SIZE_PT / 2 + 1.5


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
    :func:`label_clashes` finds none, with the axes widened by each of
    :data:`LABEL_PADS` in turn (else the placement with the fewest is kept,
    as placed and checked).
    A label moved away from its point gets a thin grey leader.
    """
    fig = cast(Figure, ax.figure)  # a figure of figures.subplots: its own Agg canvas
    fig.draw_without_rendering()
    limits = ax.get_xlim(), ax.get_ylim()
    best: tuple[tuple[int, int], float, list[Text], list[Any]] | None = None
    for pad, settings in ((p, s) for p in LABEL_PADS for s in LABEL_ATTEMPTS) if points else ():
        _widen(ax, limits, pad)  # room for the labels of the outermost points, inside the axes
        texts, arrows = _adjusted_labels(ax, points, labels, colours, fontsize, settings)
        clashes = label_clashes(ax, texts, points)
        if best is not None and clashes >= best[0]:
            _remove(*texts, *arrows)
            continue
        if best is not None:
            _remove(*best[2], *best[3])
        best = (clashes, pad, texts, arrows)
        if clashes == (0, 0):
            break
    if best is None:
        return []
    _widen(ax, limits, best[1])  # the kept labels are where they were checked
    return best[2]


def _remove(*artists: Any) -> None:
    """Take ``artists`` (labels of a placement not kept, their leaders) off their axes."""
    for artist in artists:
        artist.remove()


def _widen(ax: Axes, limits: tuple[tuple[float, float], tuple[float, float]], pad_x: float) -> None:
    """Freeze the axes at ``limits`` (x, y) widened by ``pad_x`` and ``pad_x``/2.5 of the axes.

    Any scale.

    A linear axis from zero or above keeps its lower limit (a linear axis of
    a positive quantity starts at zero: :func:`qpbench.report.axes.scale_axis`).
    """
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    x_lo, y_lo = limits[0][0], limits[1][0]
    pad_y = pad_x / 2.5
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
    _inset(ax, texts, arrows, points, LABEL_MARGIN_PX)
    return texts, arrows


def _inset(
    ax: Axes,
    texts: Sequence[Text],
    arrows: Sequence[Any],
    points: Sequence[tuple[float, float]],
    margin: float,
) -> None:
    """Move each label that touches a spine ``margin`` pixels inside, its leader from it to its
    point.

    adjustText keeps a label inside the axes by pushing it flush against the
    edge; a label on the spine reads as clipped.
    """
    renderer = cast(FigureCanvasAgg, ax.figure.canvas).get_renderer()
    inside = ax.get_window_extent(renderer).padded(-margin)
    leaders = {id(a.patchA): a for a in arrows if isinstance(a, FancyArrowPatch)}
    for text, point in zip(texts, points):
        box = text.get_window_extent(renderer)
        dx = max(inside.x0 - box.x0, 0.0) + min(inside.x1 - box.x1, 0.0)
        dy = max(inside.y0 - box.y0, 0.0) + min(inside.y1 - box.y1, 0.0)
        if dx or dy:
            x, y = ax.transData.transform(text.get_position())
            mx, my = ax.transData.inverted().transform((x + dx, y + dy))
            text.set_position((float(mx), float(my)))
            if id(text) in leaders:
                leaders[id(text)].set_positions((float(mx), float(my)), point)


def label_clashes(
    ax: Axes,
    texts: Sequence[Text],
    points: Sequence[tuple[float, float]],
    margin: float = LABEL_MARGIN_PX - 0.5,
) -> tuple[int, int]:
    """``(overlaps, covered)`` in renderer extents: pairs of labels that overlap plus labels not
    at least ``margin`` pixels inside the axes (none touches a spine), and labels over another
    label's point (its marker and a clearance, :data:`MARKER_RADIUS_PT`)."""
    renderer = cast(FigureCanvasAgg, ax.figure.canvas).get_renderer()  # figures.subplots' canvas
    boxes = [text.get_window_extent(renderer) for text in texts]
    inside = ax.get_window_extent(renderer).padded(-margin)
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
