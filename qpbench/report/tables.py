"""The tables a user reads, defined once.

The comparison's columns, formats and marks, and ``summary.*``.

:data:`TABLE_COLUMNS` is the full table (``summary.md``, ``report.html``),
:data:`TERMINAL_COLUMNS` the one a terminal shows at 80 columns; cells are
formatted by :func:`table_cell` and :func:`terminal_cell`, marked where the
run's summary flags them (:data:`FLAGGED`: an acceleration above the robot's
limit).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from qpbench.common.files import csv_text, write_atomic, write_json
from qpbench.common.verdicts import NOT_CONVERGED, safety_word

#: Columns of the comparison table: (summary key, header, format).
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("backend", "backend", "{}"),
    ("tip_rms_mm", "tip RMS [mm]", "{:.3f}"),
    ("tip_max_mm", "tip max [mm]", "{:.3f}"),
    ("rcm_rms_mm", "RCM RMS [mm]", "{:.3f}"),
    ("rcm_max_mm", "RCM max [mm]", "{:.3f}"),
    ("mu_mean", "mu mean", "{:.4f}"),
    ("mu_min", "mu min", "{:.4f}"),
    ("mu_gain_pct", "mu gain [%]", "{:+.2f}"),
    ("convergence_time_s", "conv. [s]", "{:.3f}"),
    ("solve_us_median", "solve med [us]", "{:.1f}"),
    ("solve_us_p99", "solve p99 [us]", "{:.1f}"),
    ("solve_first_us", "solve 1st [us]", "{:.1f}"),
    ("solve_warm_us_median", "solve warm med [us]", "{:.1f}"),
    ("deadline_miss_pct", "deadline miss [%]", "{:.2f}"),
    ("deadline_miss_run_max", "misses in a row", "{}"),
    ("unverified_steps", "unverified steps", "{}"),
    ("command_violations", "limit viol. (cmd)", "{}"),
    ("measured_violations", "limit viol. (plant)", "{}"),
    ("failures", "failures", "{}"),
    ("rcm_breach_s", "RCM breach [s]", "{:.3f}"),
    ("accel_max", "accel max [rad/s^2]", "{:.3g}"),
    ("safe", "safe", "{}"),
)
#: Cells marked where the run's summary says so: key -> (the summary key that flags it, the mark
#: appended to the cell).
FLAGGED: dict[str, tuple[str, str]] = {"accel_max": ("accel_violations", " > limit")}
#: The comparison table on a terminal, readable at 80 columns: (header, summary keys) of paired
#: columns, with units in the headers; the full table is ``summary.md`` (:data:`TABLE_COLUMNS`).
TERMINAL_COLUMNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("backend", ("backend",)),
    ("tip [mm]\nRMS/max", ("tip_rms_mm", "tip_max_mm")),
    ("RCM max\n[mm]", ("rcm_max_mm",)),
    ("solve [µs]\nmed/p99", ("solve_us_median", "solve_us_p99")),
    ("miss\n[%]", ("deadline_miss_pct",)),
    ("fail/\nsafe", ("failures", "safe")),
)
#: The terminal's marks (as :data:`FLAGGED`), explained under the table by :data:`TERMINAL_NOTES`.
TERMINAL_FLAGGED: dict[str, tuple[str, str]] = {
    "safe": ("accel_violations", "*"),
    "failures": ("unverified_steps", "!"),
}
TERMINAL_NOTES = {
    "accel_violations": "*: commanded acceleration above the robot's limit",
    "unverified_steps": "!: steps reported solved that violate their QP (unverified_steps)",
    "deadline_miss_pct": "miss: ticks over their deadline (the period, or --budget-us)",
}


def format_cell(value: Any, fmt: str) -> str:
    """A table cell: ``-`` for a missing value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(value)


def flagged(
    summary: Mapping[str, Any], key: str, marks: Mapping[str, tuple[str, str]] = FLAGGED
) -> bool:
    """Whether the cell ``key`` of ``summary`` carries its mark of ``marks`` (:data:`FLAGGED`:
    ``accel_max`` above the robot's acceleration limit, ``accel_violations`` > 0; never for a
    summary without the flag's key)."""
    return key in marks and bool(summary.get(marks[key][0]))


def table_cell(summary: Mapping[str, Any], key: str, fmt: str) -> str:
    """A cell of :data:`TABLE_COLUMNS`: :func:`verdict_cell` or :func:`format_cell`, its mark.

    The mark is the cell's :data:`FLAGGED` one, where the summary flags it.
    """
    text = verdict_cell(summary, key)
    text = format_cell(summary.get(key), fmt) if text is None else text
    return text + FLAGGED[key][1] if flagged(summary, key) else text


def verdict_cell(summary: Mapping[str, Any], key: str) -> str | None:
    """The word of a verdict cell (:mod:`qpbench.common.verdicts`), None for a cell of a number.

    ``safe`` reads safe or UNSAFE; a null ``convergence_time_s`` of a run that did not crash
    reads not converged (a summary without the key: ``-``).
    """
    if key == "safe":
        return safety_word(summary.get("safe"))
    if key == "convergence_time_s" and key in summary and summary[key] is None:
        return None if summary.get("error") else NOT_CONVERGED
    return None


def terminal_cell(key: str, value: Any) -> str:
    """A cell of :data:`TERMINAL_COLUMNS`: as few characters as the value needs at its precision."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if key.endswith("_mm"):
        return (
            f"{value:.3f}"
            if abs(value) < 10
            else f"{value:.1f}"
            if abs(value) < 1000
            else f"{value:.0f}"
        )
    if key.endswith("_us") or "_us_" in key:
        return f"{value:.1f}" if abs(value) < 100 else f"{value:.0f}"
    if key == "deadline_miss_pct":
        return f"{value:.1f}" if abs(value) < 10 else f"{value:.0f}"
    if key == "mu_mean":
        return f"{value:.4f}"
    if key == "mu_gain_pct":
        return f"{value:+.2f}"
    if key == "safe":
        return safety_word(bool(value))
    return str(value)


def terminal_rows(summaries: Iterable[dict[str, Any]]) -> list[list[str]]:
    """The terminal table (:data:`TERMINAL_COLUMNS`) as strings, one row per backend; pairs as
    ``a/b``; the :data:`TERMINAL_FLAGGED` marks appended."""
    return [
        ["/".join(_terminal_text(s, k) for k in keys) for _, keys in TERMINAL_COLUMNS]
        for s in summaries
    ]


#: The last line under the terminal table: what it leaves out, and where it is.
TERMINAL_MORE = "μ gain, RCM RMS, convergence and the rest: summary.md, report.html"


def terminal_notes(summaries: Iterable[dict[str, Any]]) -> list[str]:
    """The :data:`TERMINAL_NOTES` of the marks some row of the terminal table carries, then
    :data:`TERMINAL_MORE`."""
    rows = list(summaries)
    notes = [note for key, note in TERMINAL_NOTES.items() if any(s.get(key) for s in rows)]
    return [*notes, TERMINAL_MORE]


def _terminal_text(summary: dict[str, Any], key: str) -> str:
    text = terminal_cell(key, summary.get(key))
    if flagged(summary, key, TERMINAL_FLAGGED):
        return text + TERMINAL_FLAGGED[key][1]
    return text


def table_rows(summaries: Iterable[dict[str, Any]]) -> list[list[str]]:
    """The comparison table as strings, one row per backend."""
    return [[table_cell(s, key, fmt) for key, _, fmt in TABLE_COLUMNS] for s in summaries]


def markdown_table(summaries: Iterable[dict[str, Any]]) -> str:
    """The comparison table in GitHub Markdown."""
    headers = [header for _, header, _ in TABLE_COLUMNS]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(summaries)]
    return "\n".join(lines) + "\n"


def summary_csv(summaries: list[dict[str, Any]]) -> str:
    """Every summary key, one row per backend (:func:`qpbench.common.files.csv_text`)."""
    return csv_text(summaries)


def write_summaries(out: Path, summaries: list[dict[str, Any]], title: str) -> None:
    """``summary.csv``, ``summary.json`` and ``summary.md`` in ``out``."""
    write_atomic(out / "summary.csv", summary_csv(summaries))
    write_json(out / "summary.json", summaries)
    write_atomic(out / "summary.md", f"# {title}\n\n" + markdown_table(summaries))
