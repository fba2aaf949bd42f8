"""The stress suite: every stress scenario in every formulation, side by side.

``qpbench stress`` runs :func:`qpbench.compare` on each scenario of
:data:`STRESS_SCENARIOS` (``problems/``, issue 12) in each formulation, into
``OUT/<scenario>-<formulation>/``, then :func:`write_stress_report` writes

- ``stress.md``: one table per formulation, a row per backend and a column per
  scenario, each cell ``RCM max [mm] / held ticks`` and ``UNSAFE`` where the
  run was (``docs/harness.md``, "Safety keys");
- ``stress.json``: the same numbers;
- ``stress-<formulation>.png``: :func:`qpbench.plots.stress_figure`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from qpbench.plots import write_stress_figure
from qpbench.results import format_cell, write_atomic, write_json

#: The stress scenarios of ``problems/``, in the order of ``docs/scenarios.md``.
STRESS_SCENARIOS = ("fast", "unreachable", "start_moving", "near_limit", "singular", "disturbance", "noise", "payload")
#: The formulations the suite compares by default: (22) as the benchmark runs it, and the one that degrades gracefully.
STRESS_FORMULATIONS = ("projected", "soft")


def folder(out: Path, scenario: str, formulation: str) -> Path:
    """The compare folder of ``scenario`` in ``formulation`` under ``out``."""
    return Path(out) / f"{scenario}-{formulation}"


def cell(summary: dict[str, Any] | None) -> str:
    """``RCM max / held ticks`` of one run, ``UNSAFE`` appended when it was; ``-`` for a missing run."""
    if summary is None or summary.get("error"):
        return "crashed" if summary else "-"
    text = f"{format_cell(summary.get('rcm_max_mm'), '{:.3g}')} / {summary.get('held_ticks', summary.get('failures'))}"
    return text if summary.get("safe", True) else f"**{text} UNSAFE**"


def collect(out: Path, scenarios: Sequence[str], formulations: Sequence[str]) -> dict[str, dict[str, dict[str, Any]]]:
    """``formulation -> scenario -> backend -> summary`` of the finished folders under ``out``."""
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for formulation in formulations:
        for scenario in scenarios:
            path = folder(out, scenario, formulation) / "summary.json"
            if path.exists():
                rows = {s["backend"]: s for s in json.loads(path.read_text())}
                table.setdefault(formulation, {})[scenario] = rows
    return table


def markdown(table: dict[str, dict[str, dict[str, Any]]]) -> str:
    """``stress.md``: per formulation, a row per backend and a column per scenario (:func:`cell`)."""
    lines = ["# Stress suite: RCM max [mm] / held ticks per run (UNSAFE: RCM breach, limit violation or held tick)", ""]
    for formulation, scenarios in table.items():
        backends = list(dict.fromkeys(name for rows in scenarios.values() for name in rows))
        lines += [f"## {formulation}", "", "| backend | " + " | ".join(scenarios) + " | safe in |",
                  "|---|" + "---|" * (len(scenarios) + 1)]
        for name in backends:
            runs = [rows.get(name) for rows in scenarios.values()]
            safe = sum(1 for s in runs if s and s.get("safe"))
            lines.append(f"| {name} | " + " | ".join(cell(s) for s in runs) + f" | {safe}/{len(runs)} |")
        lines.append("")
    return "\n".join(lines)


def write_stress_report(out: Path, scenarios: Sequence[str] = STRESS_SCENARIOS,
                        formulations: Sequence[str] = STRESS_FORMULATIONS) -> list[Path]:
    """``stress.md``, ``stress.json`` and one ``stress-<formulation>.png`` per formulation in ``out``; the paths."""
    out = Path(out)
    table = collect(out, scenarios, formulations)
    if not table:
        raise ValueError(f"{out}: no finished stress folder (<scenario>-<formulation>/summary.json) to report")
    write_atomic(out / "stress.md", markdown(table))
    write_json(out / "stress.json", table)
    paths = [out / "stress.md", out / "stress.json"]
    for formulation, rows in table.items():
        folders = [folder(out, scenario, formulation) for scenario in rows]
        paths.append(write_stress_figure(out / f"stress-{formulation}.png", folders))
    return paths
