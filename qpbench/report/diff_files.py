"""What ``qpbench diff`` shows and writes of a :class:`~qpbench.report.diff.Diff`.

The cells and the lines a table shows (:func:`cell`, :func:`shown`), the verdict in one
sentence (:func:`summary_line`), and the files: ``diff.md`` (:func:`markdown`) and
``diff.json`` (:func:`as_json`), written atomically by :func:`write_diff`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from qpbench.common.files import json_ready, write_atomic, write_json
from qpbench.report.diff import CRASHED, FAILING, IMPROVED, REGRESSED, SAME, WITHIN, Diff, Line


def cell(value: Any) -> str:
    """A value as the diff's tables show it: ``-`` for null, ``ok``/``NO`` for a flag."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, bool):
        return "ok" if value else "NO"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def shown(lines: Iterable[Line], every: bool = False) -> list[Line]:
    """The lines a terminal shows: those that changed (``every``: all of them)."""
    return [line for line in lines if every or line.verdict != SAME]


def summary_line(result: Diff) -> str:
    """One sentence: how many lines regressed, of how many compared."""
    counts = {verdict: 0 for verdict in (REGRESSED, CRASHED, IMPROVED, WITHIN, SAME)}
    for line in result.lines:
        counts[line.verdict] = counts.get(line.verdict, 0) + 1
    verdict = "REGRESSED" if result.exit_status else "no regression"
    parts = ", ".join(f"{n} {word}" for word, n in counts.items() if n)
    return f"{verdict}: {parts} (of {len(result.lines)} lines)"


def markdown(result: Diff) -> str:
    """``diff.md``: the folders, configuration differences, thresholds and every line."""
    t = result.thresholds
    lines = [
        f"# qpbench diff: {result.kind}",
        "",
        f"- old: `{result.old}`",
        f"- new: `{result.new}`",
        f"- thresholds: errors and counts {100 * t.rtol:g} %, shares {t.points:g} points, "
        f"timings x{t.time_factor:g} or the folders' own noise"
        + (f", overrides {dict(t.overrides)}" if t.overrides else ""),
        *[
            f"- configuration differs: {k}: {a!r} -> {b!r}"
            for k, (a, b) in result.config_differences.items()
        ],
        "",
        f"**{summary_line(result)}**",
        "",
        "| row | metric | old | new | change | threshold | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {x.row} | {x.label} | {cell(x.old)} | {cell(x.new)} | {x.change} | {x.threshold} | "
        f"{'**' + x.verdict + '**' if x.verdict in FAILING else x.verdict} |"
        for x in result.lines
    ]
    return "\n".join(lines) + "\n"


def as_json(result: Diff) -> dict[str, Any]:
    """``diff.json``: the :class:`Diff` as plain JSON, with its exit status."""
    return json_ready(
        {
            "old": str(result.old),
            "new": str(result.new),
            "kind": result.kind,
            "thresholds": {
                **asdict(result.thresholds),
                "overrides": dict(result.thresholds.overrides),
            },
            "config_differences": {k: list(v) for k, v in result.config_differences.items()},
            "regressions": len(result.regressions),
            "exit_status": result.exit_status,
            "lines": [asdict(line) for line in result.lines],
        }
    )


def write_diff(result: Diff, out: Path) -> list[Path]:
    """``diff.md`` and ``diff.json`` in ``out``, each written atomically; their paths."""
    out = Path(out)
    write_atomic(out / "diff.md", markdown(result))
    write_json(out / "diff.json", as_json(result))
    return [out / "diff.md", out / "diff.json"]
