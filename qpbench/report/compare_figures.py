"""The figures of a compare folder: the paper's Figs. 4-8, latency and (with summaries) Pareto.

:func:`write_figures` renders :data:`FIGURES` (and :data:`PARETO`) as PNG,
atomically; the figures themselves live in :mod:`qpbench.report.figures`
(time series) and :mod:`qpbench.report.performance_figures` (speed).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from qpbench.report.figures import (
    Group,
    Series,
    backend_kinds,
    joint_figure,
    make_groups,
    manipulability_figure,
    rcm_error_figure,
    save,
    tip_error_figure,
    trajectory_figure,
)
from qpbench.report.performance_figures import latency_figure, pareto_figure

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


def write_figures(
    out: Path,
    runs: Mapping[str, Series],
    summaries: Sequence[Mapping[str, Any]] | None = None,
    kinds: Mapping[str, bool] | None = None,
) -> list[Path]:
    """Render every figure of :data:`FIGURES` into ``out``; return the paths.

    And :data:`PARETO` with ``summaries``.

    ``kinds`` (``name -> is_qp``, default: from the registry) names the groups' kinds in the
    legends.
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
