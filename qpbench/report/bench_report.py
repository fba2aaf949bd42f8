"""The instance benchmark's report: ``bench.csv``, ``aggregate.json``, ``report.md``, figure.

With what warm starting gains each solver (:func:`warm_gain`, ``warm_gain.json``
and a section of ``report.md``), each backend's settings in force
(``settings.json``) and the checksum of the non-timing results in
``environment.json`` (``docs/bench.md``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.common.files import write_atomic, write_json
from qpbench.experiments.environment import record_checksum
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


def warm_gain(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """What warm starting gains, per formulation, backend and preset.

    The cold and warm runtimes of the same instances, and the median of their ratios
    cold / warm.  Paired by instance, over the instances both modes solved (status not ``failed``, a
    positive runtime); the warm sequence's first instance, solved after a reset like a cold
    one, is left out.  ``ratio_median`` above 1: warm starting is faster.
    """
    runtimes: dict[tuple[str, str, str], dict[str, dict[str, float]]] = {}
    firsts: dict[tuple[str, str, str], str] = {}
    for r in rows:
        key = (r["formulation"], r["backend"], str(r.get("preset", r.get("settings"))))
        if r["mode"] == "warm":
            firsts.setdefault(key, r["instance"])
        if r["status"] != "failed" and (r["runtime_us"] or 0) > 0:
            runtimes.setdefault(key, {}).setdefault(r["mode"], {})[r["instance"]] = r["runtime_us"]
    return [_gain(key, modes, firsts.get(key)) for key, modes in runtimes.items()]


def _gain(
    key: tuple[str, str, str], modes: dict[str, dict[str, float]], first: str | None
) -> dict[str, Any]:
    """One row of :func:`warm_gain`."""
    cold, warm = modes.get("cold", {}), modes.get("warm", {})
    both = [name for name in cold if name in warm and name != first]
    pairs = np.array([(cold[name], warm[name]) for name in both]).reshape(-1, 2)
    return {
        "formulation": key[0],
        "backend": key[1],
        "preset": key[2],
        "instances": len(both),
        "cold_median_us": _median(pairs[:, 0]),
        "warm_median_us": _median(pairs[:, 1]),
        "ratio_median": _median(pairs[:, 0] / pairs[:, 1]),
    }


def _median(values: np.ndarray) -> float | None:
    return float(np.median(values)) if values.size else None


def warm_gain_markdown(gains: list[dict[str, Any]]) -> list[str]:
    """The section of ``report.md`` on :func:`warm_gain`, a table per formulation."""
    lines = [
        "## What warm starting gains",
        "",
        "Per solver and preset, on the instances both modes solved (the warm sequence's first, "
        "solved after a reset, left out): the median runtimes and the median of the per-instance "
        "ratios cold / warm (above 1: warm starting is faster).",
        "",
    ]
    for formulation in sorted({g["formulation"] for g in gains}):
        lines += [
            f"### {formulation}",
            "",
            "| backend | preset | instances | cold median [us] | warm median [us] | cold / warm |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {g['backend']} | {g['preset']} | {g['instances']} | "
            f"{_fmt(g['cold_median_us'], '.1f')} | {_fmt(g['warm_median_us'], '.1f')} | "
            f"{_fmt(g['ratio_median'], '.2f')} |"
            for g in gains
            if g["formulation"] == formulation
        ]
        lines.append("")
    return lines


def write_outputs(
    out: Path,
    rows: list[dict[str, Any]],
    test_set: list[TestInstance],
    meta: dict[str, Any],
    settings: dict[str, Any] | None = None,
) -> None:
    """``bench.csv``, ``aggregate.json``, ``warm_gain.json``, ``report.md`` and more, in ``out``.

    The more: the exported instances, the backends' ``settings`` in force (``settings.json``)
    and the checksum of the aggregate's non-timing values (``environment.json``).
    """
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
    if settings:
        write_json(out / "settings.json", settings)
    record_checksum(out, json.loads((out / "aggregate.json").read_text()), "aggregate.json")


def write_tables(out: Path, rows: list[dict[str, Any]], test_set_summary: dict[str, Any]) -> None:
    """``aggregate.json``, ``warm_gain.json`` and ``report.md`` of the benchmark ``rows``.

    :func:`~qpbench.experiments.bench_stats.aggregate` and :func:`warm_gain`.
    """
    gains = warm_gain(rows)
    write_json(out / "aggregate.json", aggregate(rows))
    write_json(out / "warm_gain.json", gains)
    markdown = report_markdown(rows, test_set_summary) + "\n" + "\n".join(warm_gain_markdown(gains))
    write_atomic(out / "report.md", markdown)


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
