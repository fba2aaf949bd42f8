"""The instance benchmark's report: ``bench.csv``, ``aggregate.json``, ``report.md``, figure.

See ``docs/bench.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from qpbench.common.files import write_atomic, write_json
from qpbench.experiments.bench import MODES
from qpbench.experiments.bench_stats import (
    GEOMETRIC_SHIFT_S,
    TIME_LIMIT_S,
    aggregate,
    qpbenchmark_view,
    read_rows,
    rows_to_csv,
)
from qpbench.experiments.test_set import TestInstance
from qpbench.experiments.bench_export import (
    diagnostics_summary,
    export_test_set,
    write_qpbenchmark_modules,
)


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


#: What the report says of its rules against qpbenchmark's (docs/bench.md).
DIFFERENCES = (
    "Success is qpbenchmark's rule: the solver reported success and the primal residual, dual "
    "residual and duality gap (computed by qpsolvers.Solution, as qpbenchmark does) are each "
    "strictly below the tolerance. The runtime median and p95 are over the successful solves "
    "only, the count of the others beside them (`failed`): a failed solve's time (0 where the "
    "solver raised) is no runtime; `-` where none succeeded. Runtime score (SGM ratio) is "
    "qpbenchmark's: the shifted "
    f"geometric mean of the runtimes in seconds, shift {GEOMETRIC_SHIFT_S:g}, a solve without a "
    f"solution counted as its time limit ({TIME_LIMIT_S:g} s), divided by the best backend's. At "
    "microsecond runtimes a 10 s shift makes it the ratio of mean runtimes, and one failure "
    "outweighs thousands of solves: read the medians and p95 for speed.",
    "Where the per-formulation tables differ from qpbenchmark, by design: (1) the tolerance at "
    "preset `default` is the solver's own default accuracy (docs/backends.md), qpbenchmark's is 1; "
    "(2) each table is one formulation and mode, and the SGM ratio is among its backends, where "
    "qpbenchmark pools the whole test set; (3) runtimes are the median of the repeats, qpbenchmark "
    "times one solve, and the warm mode has no qpbenchmark counterpart; (4) no time limit is set, "
    "qpbenchmark sets 10 s where a solver takes one; (5) success [%] counts every instance, "
    "success w/ ref. [%] those with a reference solution, the only ones in qpbenchmark's test set "
    "`qpbench_PROBLEM.py`.",
)


def report_markdown(rows: list[dict[str, Any]], test_set_summary: dict[str, Any]) -> str:
    """The Markdown report.

    Test set, qpbenchmark's view of it, then one table per formulation and mode.
    """
    sets = test_set_summary.get("qpbenchmark", {})
    lines = [
        f"# Instance benchmark: {test_set_summary['problem']}",
        "",
        f"{test_set_summary['instances']} instances per formulation ({test_set_summary['tags']}), "
        f"seed {test_set_summary['seed']}, each solve repeated {test_set_summary['repeats']} times "
        "(median).",
        "",
        *[f"{paragraph}\n" for paragraph in DIFFERENCES],
        "Instance diagnostics per formulation (see `diagnostics.csv`): "
        + test_set_summary["diagnostics"],
        "",
    ]
    view = qpbenchmark_view(rows)
    if view:
        lines += [
            "## qpbenchmark test set",
            "",
            f"`{sets.get('reference', 'qpbench_PROBLEM.py')}` ({sets.get('reference_count', '?')} "
            f"instances with a reference solution; `{sets.get('no_reference', '?')}` holds the "
            f"{sets.get('no_reference_count', '?')} without). What `qpbenchmark` reports for it "
            "(cold solves through qpsolvers, its tolerances: 1 at `default`), from the rows of "
            "this benchmark:",
            "",
            "| solver | settings | problems | success [%] | SGM ratio |",
            "|---|---|---|---|---|",
            *[
                f"| {v['solver']} | {v['settings']} | {v['problems']} | "
                f"{_fmt(v['success_rate'], '.1f')} | {v['runtime_sgm_ratio']:.1f} |"
                for v in view
            ],
            "",
        ]
    header = (
        "| backend | preset | success [%] | success w/ ref. [%] | found [%] | failed | median [us] "
        "| p95 [us] | SGM ratio | primal res. p50 | p95 | qdot err. p95 |"
    )
    for formulation in sorted({r["formulation"] for r in rows}):
        for mode in MODES:
            lines += [f"## {formulation}, {mode}", "", header, "|" + "---|" * 12]
            for a in aggregate(
                [r for r in rows if r["formulation"] == formulation and r["mode"] == mode]
            ):
                lines.append(
                    f"| {a['backend']} | {a['preset']} | {_fmt(a['success_rate'], '.1f')} | "
                    f"{_fmt(a['success_ref_rate'], '.1f')} | {_fmt(a['found_rate'], '.1f')} | "
                    f"{a['failed']} | {_fmt(a['runtime_median_us'], '.1f')} | "
                    f"{_fmt(a['runtime_p95_us'], '.1f')} | {a['runtime_sgm_ratio']:.1f} | "
                    f"{_fmt(a['primal_residual_p50'], '.1e')} | "
                    f"{_fmt(a['primal_residual_p95'], '.1e')} | "
                    f"{_fmt(a['qdot_error_p95'], '.1e')} |"
                )
            lines.append("")
    return "\n".join(lines)


def write_outputs(
    out: Path, rows: list[dict[str, Any]], test_set: list[TestInstance], meta: dict[str, Any]
) -> None:
    """``bench.csv``, ``aggregate.json``, ``report.md`` and the exported instances in ``out``."""
    tags: dict[str, int] = {}
    for t in test_set:
        tags[t.state.tag] = tags.get(t.state.tag, 0) + 1
    n_form = len({t.instance.formulation for t in test_set}) or 1
    export_test_set(test_set, out / "instances")
    summary = {
        **meta,
        "instances": len(test_set) // n_form,
        "tags": ", ".join(f"{k} {v // n_form}" for k, v in tags.items()),
        "diagnostics": diagnostics_summary(test_set),
        "qpbenchmark": write_qpbenchmark_modules(out, meta["problem"], test_set),
    }
    write_atomic(out / "bench.csv", rows_to_csv(rows))
    write_tables(out, rows, summary)
    write_json(out / "test_set.json", summary)


def write_tables(out: Path, rows: list[dict[str, Any]], test_set_summary: dict[str, Any]) -> None:
    """``aggregate.json`` (:func:`~qpbench.experiments.bench_stats.aggregate`) and ``report.md`` of
    the benchmark ``rows``."""
    write_json(out / "aggregate.json", aggregate(rows))
    write_atomic(out / "report.md", report_markdown(rows, test_set_summary))


def rewrite_tables(out: Path) -> None:
    """:func:`write_tables` again from the folder's ``bench.csv`` and ``test_set.json``.

    ``qpbench report`` calls it, so that a folder written by an older
    version gets today's statistics without solving anything again.
    """
    write_tables(Path(out), read_rows(Path(out) / "bench.csv"), summary_from_folder(Path(out)))


def summary_from_folder(out: Path) -> dict[str, Any]:
    """The test-set summary written by :func:`write_outputs`."""
    return json.loads((out / "test_set.json").read_text())


def write_bench_figures(out: Path) -> list[Path]:
    """The Pareto figure of an instance-benchmark folder (from its ``aggregate.json``)."""
    from qpbench.report.figures import save  # matplotlib only when drawing
    from qpbench.report.performance_figures import bench_pareto_figure

    aggregate = json.loads((Path(out) / "aggregate.json").read_text())
    save(bench_pareto_figure(aggregate), Path(out) / "pareto.png")
    return [Path(out) / "pareto.png"]
