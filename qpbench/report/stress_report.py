"""The stress suite's report: ``stress.md``, ``stress.json``, ``floor.json`` and one figure per formulation.

:func:`write_stress_report` reads the suite's compare folders
(:mod:`qpbench.experiments.stress`) and writes

- ``stress.md``: one table per formulation, a row per backend and a column per
  scenario, each cell ``RCM max [mm] / held ticks`` and ``UNSAFE`` where the
  run was (``docs/harness.md``, "Safety keys"), with whose fault it is
  (``plant`` or ``controller``, :func:`qpbench.experiments.floor.verdict`) where the
  floors were computed; then, per formulation, what limits each scenario and
  its floors (:func:`qpbench.experiments.floor.scenario_summary`);
- ``stress.json``: the same numbers (each summary with its ``verdict``);
- ``floor.json``: ``formulation -> scenario ->`` the floor summary of the folder;
- ``stress-<formulation>.png``: :func:`qpbench.report.figures.stress_figure`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from qpbench.common.files import write_atomic, write_json
from qpbench.experiments import floor
from qpbench.experiments.stress import STRESS_FORMULATIONS, STRESS_SCENARIOS, folder, scenario_name
from qpbench.report.figures import write_stress_figure
from qpbench.report.tables import format_cell


def cell(summary: dict[str, Any] | None) -> str:
    """``RCM max / held ticks`` of one run, ``UNSAFE`` appended when it was, with its ``verdict``.

    ``-`` for a missing run, ``crashed`` for a crashed one.
    """
    if summary is None or summary.get("error"):
        return "crashed" if summary else "-"
    held = summary.get("held_ticks", summary.get("failures"))
    text = f"{format_cell(summary.get('rcm_max_mm'), '{:.3g}')} / {held}"
    if summary.get("safe", True):
        return text
    fault = summary.get("verdict")
    return f"**{text} UNSAFE**" + (f" ({fault})" if fault in ("plant", "controller") else "")


def collect(out: Path, scenarios: Sequence[str],
            formulations: Sequence[str]) -> dict[str, dict[str, dict[str, Any]]]:
    """``formulation -> scenario -> backend -> summary`` of the finished folders under ``out``.

    Each summary gets the ``verdict`` of the folder's ``floor.json`` where it has one.
    """
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for formulation in formulations:
        for scenario in scenarios:
            path = folder(out, scenario, formulation) / "summary.json"
            if path.exists():
                verdicts = _floor_summary(path.parent).get("runs", {})
                rows = {s["backend"]: s for s in json.loads(path.read_text())}
                for name, summary in rows.items():
                    summary["verdict"] = verdicts.get(name, {}).get("verdict")
                table.setdefault(formulation, {})[scenario_name(scenario)] = rows
    return table


def _floor_summary(path: Path) -> dict[str, Any]:
    """The ``floor.json`` of a compare folder, ``{}`` if there is none."""
    file = Path(path) / floor.SUMMARY_FILE
    return json.loads(file.read_text()) if file.exists() else {}


def floors(out: Path,
           table: dict[str, dict[str, dict[str, Any]]]) -> dict[str, dict[str, dict[str, Any]]]:
    """``formulation -> scenario ->`` floor summary (``floor.json``) of the folders of ``table``."""
    found: dict[str, dict[str, dict[str, Any]]] = {}
    for formulation, scenarios in table.items():
        for scenario in scenarios:
            summary = _floor_summary(folder(out, scenario, formulation))
            if summary:
                found.setdefault(formulation, {})[scenario] = summary
    return found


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


def floor_markdown(found: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Per formulation, what limits each scenario (plant or controllers), and its floors."""
    headers = ["scenario", "verdict", "unsafe: plant / controller", "kinematic", "this plant",
               "this plant, open loop", "stiff, open loop", "stiff, closed loop"]
    lines = ["# Plant or controller", "", FLOOR_INTRO, ""]
    for formulation, scenarios in found.items():
        lines += [f"## {formulation}", "", "| " + " | ".join(headers) + " |",
                  "|---" * len(headers) + "|"]
        lines += [_floor_line(scenario, summary) for scenario, summary in scenarios.items()]
        lines += [""] + [f"- {name}: {summary['headline']}" for name, summary in scenarios.items()]
        lines.append("")
    return "\n".join(lines)


#: What the "Plant or controller" part of ``stress.md`` says first.
FLOOR_INTRO = (
    "An unsafe run is the controller's when the controller is unsafe on the kinematic plant too "
    "(perfect tracking of its own commands), the plant's when it is safe there. Floors: RCM max "
    "[mm] of the best run the plant limits (else of the best unsafe run), in closed loop on the "
    "kinematic plant, on this plant (the run), and for the kinematic run's commands replayed open "
    "loop on this plant and on the stiff plant (docs/harness.md, *Plant floors*)."
)


def _floor_line(scenario: str, summary: dict[str, Any]) -> str:
    """A row of :func:`floor_markdown`: the label, the counts, the floors."""
    f, c = summary["floors"], summary["counts"]
    keys = ("kinematic", "dynamic", "dynamic_replay", "stiff_replay", "stiff_closed_loop")
    label = f"**{summary['label']}**" if summary["label"] == "plant-limited" else summary["label"]
    floors_ = " | ".join(format_cell(f.get(k), "{:.3g}") for k in keys)
    counts = f"{c['plant']} / {c['controller']} of {summary['unsafe']}"
    return f"| {scenario} | {label} | {counts} | {floors_} |"


def write_stress_report(out: Path, scenarios: Sequence[str] = STRESS_SCENARIOS,
                        formulations: Sequence[str] = STRESS_FORMULATIONS) -> list[Path]:
    """``stress.md``, ``stress.json``, ``floor.json`` and ``stress-<formulation>.png`` in ``out``.

    Returns the paths written.
    """
    out = Path(out)
    table = collect(out, scenarios, formulations)
    if not table:
        raise ValueError(f"{out}: no finished stress folder (<scenario>-<formulation>/summary.json) to report")
    found = floors(out, table)
    text = markdown(table) + ("\n" + floor_markdown(found) if found else "")
    write_atomic(out / "stress.md", text)
    write_json(out / "stress.json", table)
    write_json(out / floor.SUMMARY_FILE, found)
    paths = [out / "stress.md", out / "stress.json", out / floor.SUMMARY_FILE]
    for formulation, rows in table.items():
        folders = [folder(out, scenario, formulation) for scenario in rows]
        paths.append(write_stress_figure(out / f"stress-{formulation}.png", folders))
    return paths
