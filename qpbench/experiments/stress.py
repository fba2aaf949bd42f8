"""The stress suite: every stress scenario in every formulation, side by side.

:func:`run_suite` runs a comparison (:func:`qpbench.experiments.compare.compare`)
of the backends on each scenario of :data:`STRESS_SCENARIOS` (``problems/``)
in each formulation, into ``OUT/<scenario>-<formulation>/``, on one executor
for the whole suite (worker processes, or a Dask scheduler), then, unless
told otherwise, the plant floors of its unsafe runs (:func:`compute_floors`,
:mod:`qpbench.experiments.floor`).  The side-by-side report (``stress.md``,
``stress.json``, the figures) is :mod:`qpbench.report.stress_report`'s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from qpbench.backends.registry import registry
from qpbench.experiments import floor
from qpbench.experiments.catalog import STRESS_FORMULATIONS, STRESS_SCENARIOS, folder
from qpbench.experiments.compare import Comparison, ProgressCallback, compare


def takers(backends: Sequence[str], formulation: str) -> list[str]:
    """``backends`` less those that refuse ``formulation`` (``Backend.refusal``: ``vfi``'s
    inequality row and the backends of equality tasks), which the suite leaves out of its folder."""
    found = registry()
    return [name for name in backends if not found.refusal(name, formulation)]


def run_suite(
    backends: Sequence[str],
    out: Path,
    scenarios: Sequence[str] = STRESS_SCENARIOS,
    formulations: Sequence[str] = STRESS_FORMULATIONS,
    *,
    started: Callable[[str, str], None] | None = None,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> list[Comparison]:
    """One comparison per scenario and formulation, into :func:`folder`; the comparisons.

    ``options`` are :func:`~qpbench.experiments.compare.compare`'s (plant,
    duration, jobs, scheduler, series_every, rerun, preset, settings);
    ``started(scenario, formulation)`` is called before each; a formulation's folders have
    the backends that solve it (:func:`takers`).
    """
    done = []
    for scenario in scenarios:
        for formulation in formulations:
            if started is not None:
                started(scenario, formulation)
            done.append(
                compare(
                    scenario,
                    takers(backends, formulation),
                    folder(out, scenario, formulation),
                    formulation=formulation,
                    mu_gain="none",
                    progress=progress,
                    **options,
                )
            )
    return done


def compute_floors(
    out: Path,
    scenarios: Sequence[str],
    formulations: Sequence[str],
    settings: floor.FloorSettings | None = None,
    jobs: int = 1,
    progress: floor.FloorProgress | None = None,
) -> list[dict[str, Any]]:
    """:func:`qpbench.experiments.floor.compute` on the suite's folders.

    With default settings unless ``settings``.

    Returns the records made now.
    """
    folders = [folder(out, s, f) for f in formulations for s in scenarios]
    finished = [f for f in folders if (f / "config.json").exists()]
    return floor.compute(finished, settings or floor.FloorSettings(), jobs, progress)
