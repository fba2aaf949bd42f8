"""The terminal's tables of ``show``, ``perf``, ``sweep`` and ``bench`` as :class:`Grid`\\ s.

Strings only; :func:`qpbench.report.terminal.print_grid` fits them to the
terminal (:mod:`qpbench.report.fit`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from qpbench.report.fit import Grid
from qpbench.report.tables import format_cell

Row = Mapping[str, Any]

#: The rows of ``qpbench show``: (label with its unit, diagnostics key, format).
SHOW_ROWS = (
    ("x", "n", "{}"),
    ("rows A", "rows_A", "{}"),
    ("rank A", "rank_A", "{}"),
    ("consistent", "consistent", "{}"),
    ("LS residual", "eq_residual", "{:.1e}"),
    ("min eig P", "min_eig_P", "{:.3g}"),
    ("cond W", "cond_W", "{:.2e}"),
    ("mu", "mu", "{:.4f}"),
    ("|E_rcm| [mm]", "rcm_error_mm", "{:.2e}"),
)


def show_grid(formulations: Sequence[str], diagnostics: Sequence[Row]) -> Grid:
    """``show``'s table: a row per quantity (:data:`SHOW_ROWS`), a column per formulation."""
    return Grid(
        ["quantity", *formulations],
        [
            [label, *(format_cell(d[key], fmt) for d in diagnostics)]
            for label, key, fmt in SHOW_ROWS
        ],
    )


def perf_grid(rows: Sequence[Row], stat: str, pieces: Sequence[str]) -> Grid:
    """One of ``perf``'s tables: a row per backend, its ``stat`` (median, p99) per piece (us).

    The medians' table adds the ratio to the naive tick, the failed and the late ticks (%).
    """
    extra = ["x naive", "failed %", "miss %"] if stat == "median" else []
    cells = []
    for row in rows:
        line = [row["backend"], *(format_cell(row[f"{k}_{stat}_us"], "{:.1f}") for k in pieces)]
        if extra:
            line += [
                format_cell(row["naive_ratio"], "{:.2f}"),
                format_cell(row["failed_pct"], "{:.0f}"),
                format_cell(row["deadline_miss_pct"], "{:.1f}"),
            ]
        cells.append(line)
    styles = ["red" if row["failed_pct"] else None for row in rows]
    return Grid(["backend", *pieces, *extra], cells, styles=styles)


def sweep_grid(stats: Sequence[Row], columns: Sequence[tuple[str, str, str]]) -> Grid:
    """The sweep's summary: a row per backend, ``columns`` (key, header, format)."""
    return Grid(
        [header for _, header, _ in columns],
        [[format_cell(line.get(k), f) for k, _, f in columns] for line in stats],
    )


#: The columns of ``bench``'s terminal table: (aggregate key, header, format).
BENCH_COLUMNS = (
    ("backend", "backend", "{}"),
    ("preset", "preset", "{}"),
    ("mode", "mode", "{}"),
    ("success_rate", "success [%]", "{:.1f}"),
    ("failed", "failed", "{}"),
    ("runtime_median_us", "median [us]", "{:.1f}"),
    ("runtime_p95_us", "p95 [us]", "{:.1f}"),
    ("runtime_sgm_ratio", "SGM ratio", "{:.1f}"),
)


def bench_grid(aggregate: Sequence[Row], formulation: str) -> Grid:
    """``bench``'s table of one formulation: a row per backend, preset and mode (the aggregate)."""
    rows = [a for a in aggregate if a["formulation"] == formulation]
    return Grid(
        [header for _, header, _ in BENCH_COLUMNS],
        [[format_cell(a.get(k), f) for k, _, f in BENCH_COLUMNS] for a in rows],
        keys=3,
        left=3,
    )
