"""The stress suite's report.

``stress.md``, ``stress.json``, ``floor.json`` and one figure per formulation.

:func:`write_stress_report` reads the suite's compare folders
(:mod:`qpbench.experiments.stress`) and writes

- ``stress.md``: one table per formulation, a row per backend and a column per
  scenario, each cell ``RCM max [mm] / held ticks`` and ``UNSAFE`` where the
  run was (``docs/harness.md``, "Safety keys"), with whose fault it is
  (``plant`` or ``controller``, :func:`qpbench.experiments.blame.verdict`) where the
  floors were computed; then, per formulation, what limits each scenario and
  its floors (:func:`qpbench.experiments.blame.scenario_summary`);
- ``stress.json``: the same numbers (each summary with its ``verdict``);
- ``floor.json``: ``formulation -> scenario ->`` the floor summary of the folder;
- ``stress-<formulation>.png``: :func:`qpbench.report.figures.stress_figure`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.ticker
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from qpbench.common.files import write_atomic, write_json
from qpbench.common.verdicts import UNSAFE
from qpbench.experiments import floor
from qpbench.experiments.catalog import STRESS_FORMULATIONS, STRESS_SCENARIOS, folder, scenario_name
from qpbench.report.axes import explain_empty, scale_axis
from qpbench.report.figures import LOG_FLOOR_MM, save, subplots
from qpbench.report.tables import format_cell
from qpbench.sim.safety import DEFAULT_RCM_MM, DEFAULT_TIP_MM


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
    return f"**{text} {UNSAFE}**" + (f" ({fault})" if fault in ("plant", "controller") else "")


def collect(
    out: Path, scenarios: Sequence[str], formulations: Sequence[str]
) -> dict[str, dict[str, dict[str, Any]]]:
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


def floors(
    out: Path, table: dict[str, dict[str, dict[str, Any]]]
) -> dict[str, dict[str, dict[str, Any]]]:
    """``formulation -> scenario ->`` floor summary (``floor.json``) of the folders of ``table``."""
    found: dict[str, dict[str, dict[str, Any]]] = {}
    for formulation, scenarios in table.items():
        for scenario in scenarios:
            summary = _floor_summary(folder(out, scenario, formulation))
            if summary:
                found.setdefault(formulation, {})[scenario] = summary
    return found


def markdown(table: dict[str, dict[str, dict[str, Any]]]) -> str:
    """``stress.md``: per formulation, a row per backend and a column per scenario.

    Cells by :func:`cell`.
    """
    lines = [
        f"# Stress suite: RCM max [mm] / held ticks per run ({UNSAFE}: RCM breach, limit "
        "violation or held tick)",
        "",
    ]
    for formulation, scenarios in table.items():
        backends = list(dict.fromkeys(name for rows in scenarios.values() for name in rows))
        lines += [
            f"## {formulation}",
            "",
            "| backend | " + " | ".join(scenarios) + " | safe in |",
            "|---|" + "---|" * (len(scenarios) + 1),
        ]
        for name in backends:
            runs = [rows.get(name) for rows in scenarios.values()]
            safe = sum(1 for s in runs if s and s.get("safe"))
            lines.append(
                f"| {name} | " + " | ".join(cell(s) for s in runs) + f" | {safe}/{len(runs)} |"
            )
        lines.append("")
    return "\n".join(lines)


def floor_markdown(found: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Per formulation, what limits each scenario (plant or controllers), and its floors."""
    headers = [
        "scenario",
        "verdict",
        "unsafe: plant / controller",
        "kinematic",
        "this plant",
        "this plant, open loop",
        "stiff, open loop",
        "stiff, closed loop",
    ]
    lines = ["# Plant or controller", "", FLOOR_INTRO, ""]
    for formulation, scenarios in found.items():
        lines += [
            f"## {formulation}",
            "",
            "| " + " | ".join(headers) + " |",
            "|---" * len(headers) + "|",
        ]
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


def write_stress_report(
    out: Path,
    scenarios: Sequence[str] = STRESS_SCENARIOS,
    formulations: Sequence[str] = STRESS_FORMULATIONS,
) -> list[Path]:
    """``stress.md``, ``stress.json``, ``floor.json`` and ``stress-<formulation>.png`` in ``out``.

    Returns the paths written.
    """
    out = Path(out)
    table = collect(out, scenarios, formulations)
    if not table:
        raise ValueError(
            f"{out}: no finished stress folder (<scenario>-<formulation>/summary.json) to report"
        )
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


def stress_figure(scenarios: Mapping[str, Sequence[Mapping[str, Any]]]) -> Figure:
    """One row per scenario: RCM max and tip max (mm) and held ticks, one dot per backend.

    ``scenarios`` maps a title to the summaries of a compare folder.  The
    safety thresholds (``rcm_safety_mm``, ``tip_safety_mm`` of the summaries,
    else the defaults of ``[safety]``) are dashed lines; a dot beyond its
    threshold, or with held ticks (``held_ticks`` where the summary has it,
    else ``failures``), is red.  Backends keep one row order in every panel.
    The error axes are log where the values and the threshold span a
    decade, else linear from zero (:func:`~qpbench.report.figures.scale_axis`);
    a panel without a value says so.
    """
    names = list(dict.fromkeys(s["backend"] for rows in scenarios.values() for s in rows))
    ypos = {name: len(names) - i for i, name in enumerate(names)}
    first = next((s for rows in scenarios.values() for s in rows), {})
    rcm_mm, tip_mm = (
        first.get("rcm_safety_mm", DEFAULT_RCM_MM),
        first.get("tip_safety_mm", DEFAULT_TIP_MM),
    )
    metrics = (
        ("rcm_max_mm", "RCM max [mm]", rcm_mm),
        ("tip_max_mm", "tip max [mm]", tip_mm),
        ("held_ticks", "held ticks", None),
    )
    fig, axes = subplots(
        len(scenarios),
        3,
        figsize=(13, 0.3 * len(names) * len(scenarios) + 1.5),
        layout="constrained",
        squeeze=False,
        sharey=True,
    )
    for row, (title, summaries) in enumerate(scenarios.items()):
        for col, (key, label, bound) in enumerate(metrics):
            ax = axes[row, col]
            values = {s["backend"]: _stress_value(s, key) for s in summaries}
            _stress_panel(ax, {n: v for n, v in values.items() if v is not None}, ypos, bound)
            ax.set_title(f"{title}: {label}", fontsize=9)
            ax.grid(True, which="both", axis="x", alpha=0.3)
            ax.set_yticks(list(ypos.values()), list(ypos))
    fig.suptitle(
        f"Stress scenarios: RCM and tip maxima (dashed: the thresholds {rcm_mm:g} mm and "
        f"{tip_mm:g} mm) and held ticks"
    )
    return fig


def _stress_panel(
    ax: Axes, values: Mapping[str, float], ypos: Mapping[str, int], bound: float | None
) -> None:
    """The dots of one stress panel: red beyond ``bound`` (held ticks: above zero)."""
    for name, value in values.items():
        bad = value > bound if bound is not None else value > 0
        ax.plot(value, ypos[name], "o", color="#d62728" if bad else "#2ca02c", ms=6)
        if bound is None and value > 0:
            ax.annotate(
                f"{value:.0f}",
                (value, ypos[name]),
                xytext=(-6, 0),
                textcoords="offset points",
                ha="right",
                va="center",
                fontsize=7,
            )
    if not values:
        explain_empty(ax, "no value: no run of this scenario recorded it")
    if bound is None:
        return
    ax.axvline(bound, color="black", ls="--", lw=1)
    span = [*values.values(), bound]
    if scale_axis(ax, "x", span, headroom=1.3):
        ax.set_xlim(min(span) / 3, max(span) * 3)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def _stress_value(summary: Mapping[str, Any], key: str) -> float | None:
    """A stress-figure value: ``held_ticks`` falls back on ``failures``.

    Errors are floored for the log axis.
    """
    if key == "held_ticks":
        return summary.get("held_ticks", summary.get("failures"))
    value = summary.get(key)
    return None if value is None else max(value, LOG_FLOOR_MM)


def read_summaries(folder: Path) -> tuple[str, list[dict[str, Any]]]:
    """Title (problem and formulation from ``config.json``) and summaries of a compare folder."""
    folder = Path(folder)
    config = (
        json.loads((folder / "config.json").read_text())
        if (folder / "config.json").exists()
        else {}
    )
    title = f"{config.get('problem', folder.name)} ({config.get('formulation', '?')})"
    return title, json.loads((folder / "summary.json").read_text())


def write_stress_figure(path: Path, folders: Sequence[Path]) -> Path:
    """:func:`stress_figure` of several compare folders (one per scenario), saved to ``path``."""
    scenarios = dict(read_summaries(folder) for folder in folders)
    save(stress_figure(scenarios), Path(path))
    return Path(path)
