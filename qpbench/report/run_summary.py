"""``qpbench run``'s human summary: a few lines with units (``--json`` gives every key).

The run's tip and RCM errors (mm), manipulability, solve time (µs), failures,
deadline misses and safety verdict, and where its summary was written.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qpbench.common.verdicts import safety_word
from qpbench.report.tables import format_cell


def number(value: Any, unit: str = "") -> str:
    """``value`` with 3 significant digits (whole above 1000), its unit; ``-`` where missing."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    text = f"{value:.0f}" if abs(value) >= 1000 else f"{value:.3g}"
    return f"{text} {unit}".rstrip()


def summary_lines(summary: Mapping[str, Any], written: Path | None = None) -> list[str]:
    """The lines of the summary of one run (``summary``: its record); ``written``: its JSON."""
    s = summary
    head = (
        f"{s.get('problem')} ({s.get('formulation')}, {s.get('plant')} plant), "
        f"{s.get('backend')}, {number(s.get('duration_s'), 's')}, {s.get('ticks')} ticks"
    )
    if s.get("error"):
        return [head, f"  crashed: {s['error']}"]

    def n(key: str, unit: str = "") -> str:
        return number(s.get(key), unit)

    def mu(key: str) -> str:
        return format_cell(s.get(key), "{:.4f}")

    rows = [
        ("tip error", f"RMS {n('tip_rms_mm', 'mm')}, max {n('tip_max_mm', 'mm')}"),
        ("RCM error", f"max {n('rcm_max_mm', 'mm')}, RMS {n('rcm_rms_mm', 'mm')}"),
        ("mu", f"mean {mu('mu_mean')}, min {mu('mu_min')}"),
        ("solve time", f"median {n('solve_us_median', 'µs')}, p99 {n('solve_us_p99', 'µs')}"),
        ("deadline", f"{n('deadline_miss_pct', '%')} of ticks over {n('deadline_us', 'µs')}"),
        ("failures", f"{s.get('failures') or 0} ticks (held: {s.get('held_ticks') or 0})"),
        ("verdict", safety_word(s.get("safe"))),
        ("summary", f"{written} (every key)" if written else "every key: --json [FILE]"),
    ]  # fmt: skip
    return [head, *(f"  {label:<11} {text}" for label, text in rows)]
