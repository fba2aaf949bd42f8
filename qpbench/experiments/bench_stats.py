"""Statistics of instance-benchmark rows: CSV, success rates, runtimes and qpbenchmark's score.

:func:`aggregate` summarizes the rows of :func:`qpbench.experiments.bench.run_benchmark`
per (formulation, backend, preset, mode); :func:`sgm_ratios` is qpbenchmark's
runtime score (shifted geometric mean, failures at the time limit), and
:func:`qpbenchmark_view` what qpbenchmark itself would report for the
exported test set.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from qpbench.experiments.bench import PRESETS, succeeded

#: qpbenchmark's name of each preset, and its tolerance on every residual
#: (``TestSet.define_tolerances``).
QPBENCHMARK_SETTINGS = {
    "default": "default",
    "low": "low_accuracy",
    "mid": "mid_accuracy",
    "high": "high_accuracy",
}
QPBENCHMARK_TOLERANCE = {"default": 1.0, "low": 1e-3, "mid": 1e-6, "high": 1e-9}
#: qpbenchmark's time limit (s), the runtime it counts for a solve that found no solution.
TIME_LIMIT_S = 10.0
#: Shift of qpbenchmark's shifted geometric mean of runtimes, in seconds (its ``sh = 10``).
GEOMETRIC_SHIFT_S = 10.0
CSV_FIELDS = (
    "instance",
    "tag",
    "formulation",
    "has_reference",
    "backend",
    "preset",
    "mode",
    "status",
    "found",
    "success",
    "accuracy",
    "primal_residual",
    "dual_residual",
    "duality_gap",
    "runtime_us",
    "cost_error",
    "qdot_error",
    "reason",
)


def rows_to_csv(rows: list[dict[str, Any]]) -> str:
    """The benchmark rows as CSV (empty cells for undefined values)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS)
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row.get(k) is None else row[k] for k in CSV_FIELDS})
    return buffer.getvalue()


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Rows of a benchmark CSV, with numbers and booleans parsed."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        if "settings" in row:  # the column's name before 0.9
            row["preset"] = row.pop("settings")
        for key in (
            "accuracy",
            "primal_residual",
            "dual_residual",
            "duality_gap",
            "runtime_us",
            "cost_error",
            "qdot_error",
        ):
            row[key] = float(row[key]) if row[key] != "" else None
        for key in ("found", "success", "has_reference"):
            row[key] = row[key] == "True"
    return rows


def shifted_geometric_mean(values: np.ndarray, shift: float = GEOMETRIC_SHIFT_S) -> float:
    """``exp(mean(log(v + shift))) - shift``, qpbenchmark's ``shgeom``."""
    return float(np.exp(np.mean(np.log(np.asarray(values) + shift))) - shift)


def sgm_ratios(rows: list[dict[str, Any]]) -> dict[str, float]:
    """qpbenchmark's runtime score of each backend in ``rows`` (one preset).

    Its shifted geometric mean over the solves, runtimes in s, a solve that
    found no solution counted as :data:`TIME_LIMIT_S`, shift
    :data:`GEOMETRIC_SHIFT_S`, divided by the best backend's.
    """
    means = {}
    for backend in dict.fromkeys(r["backend"] for r in rows):
        runtimes = [
            r["runtime_us"] * 1e-6 if r["found"] else TIME_LIMIT_S
            for r in rows
            if r["backend"] == backend
        ]
        means[backend] = shifted_geometric_mean(np.array(runtimes))
    best = min(means.values())
    return {backend: mean / best for backend, mean in means.items()}


def _rate(flags: Iterable[bool]) -> float | None:
    """Percentage of true ``flags``; None for none."""
    flags = list(flags)
    return 100.0 * float(np.mean(flags)) if flags else None


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (formulation, backend, preset, mode): success rates, runtimes, residual percentiles.

    ``success_rate`` is over every instance of the formulation, ``success_ref_rate`` over those with
    a
    reference solution; ``runtime_sgm_ratio`` is :func:`sgm_ratios` among the backends of the same
    (formulation, preset, mode).
    """
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(
            (row["formulation"], row["backend"], row["preset"], row["mode"]), []
        ).append(row)
    sections: dict[tuple, list[dict[str, Any]]] = {}
    for (formulation, _, preset, mode), group in groups.items():
        sections.setdefault((formulation, preset, mode), []).extend(group)
    ratios = {key: sgm_ratios(section) for key, section in sections.items()}
    table = []
    for (formulation, backend, preset, mode), group in groups.items():
        runtime = np.array([r["runtime_us"] for r in group])
        primal = np.array(
            [r["primal_residual"] if r["primal_residual"] is not None else np.inf for r in group]
        )
        with np.errstate(
            invalid="ignore"
        ):  # percentiles between two infinite residuals are undefined (shown as -)
            primal_p50, primal_p95 = np.percentile(primal, 50), np.percentile(primal, 95)
        errors = [r["qdot_error"] for r in group if r["qdot_error"] is not None]
        table.append(
            {
                "formulation": formulation,
                "backend": backend,
                "preset": preset,
                "mode": mode,
                "instances": len(group),
                "success_rate": _rate(r["success"] for r in group),
                "success_ref_rate": _rate(r["success"] for r in group if r["has_reference"]),
                "found_rate": _rate(r["found"] for r in group),
                "runtime_median_us": float(np.median(runtime)),
                "runtime_p95_us": float(np.percentile(runtime, 95)),
                "runtime_sgm_ratio": ratios[formulation, preset, mode][backend],
                "primal_residual_p50": float(primal_p50),
                "primal_residual_p95": float(primal_p95),
                "qdot_error_p95": float(np.percentile(errors, 95)) if errors else None,
            }
        )
    return table


def qpbenchmark_view(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """What qpbenchmark reports for the exported test set with a reference, from qpbench's own rows.

    The cold rows of the backends through qpsolvers (``qpsolvers:NAME``, the
    solvers qpbenchmark runs) on the instances with a reference, all
    formulations together; per (solver, settings) qpbenchmark's success
    rate (its tolerances, :data:`QPBENCHMARK_TOLERANCE`) and its runtime
    score (:func:`sgm_ratios` among these solvers).
    """
    chosen = [
        r
        for r in rows
        if r["mode"] == "cold" and r["has_reference"] and r["backend"].startswith("qpsolvers:")
    ]
    view = []
    for preset in [s for s in PRESETS if any(r["preset"] == s for r in chosen)]:
        at = [r for r in chosen if r["preset"] == preset]
        ratios = sgm_ratios(at)
        for backend in ratios:
            mine = [r for r in at if r["backend"] == backend]
            success = [
                succeeded(
                    r["found"],
                    (r["primal_residual"], r["dual_residual"], r["duality_gap"]),
                    QPBENCHMARK_TOLERANCE[preset],
                )
                for r in mine
            ]
            view.append(
                {
                    "solver": backend.partition(":")[2],
                    "settings": QPBENCHMARK_SETTINGS[preset],
                    "problems": len(mine),
                    "success_rate": _rate(success),
                    "runtime_sgm_ratio": ratios[backend],
                }
            )
    return view
