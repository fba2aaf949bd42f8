"""What the CLI's commands do, as library calls: an experiment, then its report.

The experiments (:mod:`qpbench.experiments`) record runs; the report
(:mod:`qpbench.report`) renders folders; these functions do both, as
``qpbench compare``, ``qpbench sweep`` and ``qpbench stress`` do.  They are
``qpbench.compare``, ``qpbench.sweep`` and ``qpbench.stress``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from qpbench.experiments import floor
from qpbench.experiments import stress as suite
from qpbench.experiments.compare import Comparison
from qpbench.experiments.compare import compare as run_comparison
from qpbench.experiments.sweep import SweepResult
from qpbench.experiments.sweep import sweep as run_sweep
from qpbench.model.problem import Problem
from qpbench.report import html
from qpbench.report.folder import render
from qpbench.report.stress_report import write_stress_report
from qpbench.report.sweep_report import write_report as write_sweep_report


def compare(
    problem: str | Path | Problem,
    backends: Sequence[str],
    out: str | Path | None = None,
    *,
    render_folder: bool = True,
    **options: Any,
) -> Comparison:
    """:func:`qpbench.experiments.compare.compare`, then :func:`qpbench.report.folder.render`.

    The folder is rendered when ``render_folder``.

    The returned comparison then has the folder's ``summaries``, ``title``
    and ``left_out``.
    """
    outcome = run_comparison(problem, backends, out, **options)
    if render_folder:
        rendered = render(outcome.out)
        outcome.summaries, outcome.title, outcome.left_out = (
            rendered.summaries,
            rendered.title,
            rendered.left_out,
        )
    return outcome


def sweep(
    problem: str | Path,
    backends: Iterable[str],
    seeds: int | Iterable[int],
    out: str | Path,
    *,
    report: bool = True,
    **options: Any,
) -> SweepResult:
    """:func:`qpbench.experiments.sweep.sweep`, then (``report``) its report.

    The report: ``report.md``, figures, page.
    """
    result = run_sweep(problem, backends, seeds, out, **options)
    if report and result.rows:
        write_sweep_report(result.out, result.rows, result.config)
    return result


def stress(
    backends: Sequence[str],
    out: str | Path,
    scenarios: Sequence[str] = suite.STRESS_SCENARIOS,
    formulations: Sequence[str] = suite.STRESS_FORMULATIONS,
    *,
    floors: floor.FloorSettings | None = floor.DEFAULT_SETTINGS,
    jobs: int = 1,
    floor_progress: floor.FloorProgress | None = None,
    **options: Any,
) -> list[Path]:
    """The stress suite: its comparisons rendered, the floors, the report.

    The floors unless ``floors`` is None.

    ``options`` go to :func:`qpbench.experiments.stress.run_suite`.  Returns
    the files of the suite's report.
    """
    out = Path(out)
    for comparison in suite.run_suite(backends, out, scenarios, formulations, jobs=jobs, **options):
        render(comparison.out)
    if floors is not None:
        suite.compute_floors(out, scenarios, formulations, floors, jobs, floor_progress)
        for scenario in scenarios:
            for formulation in formulations:
                folder = suite.folder(out, scenario, formulation)
                if (folder / "summary.json").exists():
                    html.write_report(folder)
    return write_stress_report(out, scenarios, formulations)
