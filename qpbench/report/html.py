"""``report.html``: one self-contained page for a result folder.

The page (:func:`write_report`) holds, with no network access needed:

- warnings for unsafe or failing runs (:func:`run_warnings`);
- for a comparison, the paper's claims checked against the numbers, per
  backend (:func:`check_claims`);
- the summary table, sortable by clicking a header (units in the headers);
- every PNG figure of the folder, embedded as a base64 data URI;
- the configuration (``config.json``, ``test_set.json``), every backend's
  settings in force after the preset and ``--set`` (``settings.json``:
  :func:`settings_html`) and the environment (Python, package versions, CPU,
  its frequency governor, boost and load, the checksum of the non-timing
  results: :func:`environment_html`, recorded in ``environment.json`` at run
  time by :func:`record_environment`).

Folders it reads (:func:`read_folder`): a ``qpbench compare`` folder
(``summary.json``, one row per backend), a ``qpbench bench`` folder
(``aggregate.json``), or any folder with a ``summary.json`` (a list of flat
objects) or ``summary.csv``, and PNG figures, such as a sweep's.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpbench.report.tables import TABLE_COLUMNS
from qpbench.common.files import json_ready, read_csv, write_atomic
from qpbench.report.notices import folder_alerts
from qpbench.report.sweep_stats import STAT_COLUMNS, start_breach_note, sweep_warnings
from qpbench.experiments.environment import cpu_model, environment  # noqa: F401 - re-exported for the page
from qpbench.report.html_parts import (
    BENCH_CAPTIONS, CAPTIONS, claims_html, environment_html, esc, figures_html, floor_html,
    settings_html, table_html, warm_gain_html,
)  # fmt: skip

#: Safety keys of a run summary (shown, and warned about, where a summary has them).
SAFETY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("tip_breach_s", "tip breach [s]", "{:.3f}"),
    ("held_ticks", "held ticks", "{}"),
)
#: Columns of an instance benchmark's ``aggregate.json``.
BENCH_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("formulation", "formulation", "{}"),
    ("backend", "backend", "{}"),
    ("preset", "preset", "{}"),
    ("mode", "mode", "{}"),
    ("instances", "instances", "{}"),
    ("success_rate", "success [%]", "{:.1f}"),
    ("success_ref_rate", "success w/ ref. [%]", "{:.1f}"),
    ("found_rate", "found [%]", "{:.1f}"),
    ("failed", "failed (left out of the runtimes)", "{}"),
    ("runtime_median_us", "median [us]", "{:.1f}"),
    ("runtime_p95_us", "p95 [us]", "{:.1f}"),
    ("runtime_sgm_ratio", "SGM ratio", "{:.1f}"),
    ("primal_residual_p50", "primal res. p50", "{:.1e}"),
    ("primal_residual_p95", "primal res. p95", "{:.1e}"),
    ("qdot_error_p95", "qdot err. p95 [rad/s]", "{:.1e}"),
)
#: Units of generic columns, by the key's suffix.
UNIT_SUFFIXES = {"_mm": "mm", "_us": "us", "_s": "s", "_pct": "%", "_rate": "%", "_rad": "rad"}


@dataclass
class Folder:
    """What a report shows of a result folder (see :func:`read_folder`)."""

    path: Path
    kind: str  # "compare", "bench", "sweep" or "table"
    title: str
    rows: list[dict[str, Any]]
    columns: tuple[tuple[str, str, str], ...]
    config: dict[str, Any] = field(default_factory=dict)
    environment: dict[str, Any] | None = None
    figures: list[Path] = field(default_factory=list)
    floor: dict[str, Any] | None = None  # floor.json of a stress folder (qpbench.experiments.floor)
    settings: dict[str, Any] | None = None  # settings.json: each backend's settings in force
    warm_gain: list[dict[str, Any]] | None = None  # warm_gain.json of a bench folder


# ---------------------------------------------------------------- environment


# ---------------------------------------------------------------- reading a folder


def read_folder(folder: Path) -> Folder:
    """The table, configuration, environment and figures of a compare, bench or generic folder.

    Raises ``ValueError`` if the folder has no table (``summary.json``,
    ``aggregate.json`` or ``summary.csv``).
    """
    folder = Path(folder)
    config = _json(folder / "config.json") or {}
    if (folder / "aggregate.json").exists():
        meta = _json(folder / "test_set.json") or {}
        rows, kind, columns = _json(folder / "aggregate.json"), "bench", BENCH_COLUMNS
        title = f"Instance benchmark: {meta.get('problem', folder.name)}"
        config = {**config, **meta}
    elif (folder / "summary.json").exists() or (folder / "summary.csv").exists():
        rows = (
            _json(folder / "summary.json")
            if (folder / "summary.json").exists()
            else read_csv(folder / "summary.csv")
        )
        kind = _table_kind(rows)
        columns = (
            compare_columns(rows)
            if kind == "compare"
            else STAT_COLUMNS
            if kind == "sweep"
            else generic_columns(rows)
        )
        title = (
            _compare_title(config, folder)
            if kind == "compare"
            else config.get("title", folder.name)
        )
    else:
        raise ValueError(
            f"{folder} holds no summary table (summary.json, summary.csv or aggregate.json)"
        )
    return Folder(
        folder,
        kind,
        title,
        list(rows),
        columns,
        config,
        _json(folder / "environment.json"),
        figure_files(folder),
        _json(folder / "floor.json"),
        _json(folder / "settings.json"),
        _json(folder / "warm_gain.json"),
    )


def _json(path: Path) -> Any:
    return json.loads(path.read_text()) if path.exists() else None


def _compare_title(config: Mapping[str, Any], folder: Path) -> str:
    if not config:
        return folder.name
    return (
        f"{config.get('problem', folder.name)} ({config.get('formulation', '?')} formulation, "
        f"{config.get('plant', '?')} plant, {config.get('duration_s', '?')} s)"
    )


def compare_columns(rows: Sequence[Mapping[str, Any]]) -> tuple[tuple[str, str, str], ...]:
    """:data:`~qpbench.report.tables.TABLE_COLUMNS`, plus the safety columns some row has.

    Those of :data:`SAFETY_COLUMNS`.
    """
    return TABLE_COLUMNS + tuple(c for c in SAFETY_COLUMNS if any(c[0] in r for r in rows))


def _table_kind(rows: Sequence[Mapping[str, Any]]) -> str:
    """``compare`` (a row per run), ``sweep`` (:func:`qpbench.report.sweep_stats.backend_stats`)
    or ``table`` (anything else)."""
    if rows and all("backend" in r for r in rows):
        if any("tip_max_mm" in r for r in rows):
            return "compare"
        if all("converged_pct" in r for r in rows):
            return "sweep"
    return "table"


def generic_columns(rows: Sequence[Mapping[str, Any]]) -> tuple[tuple[str, str, str], ...]:
    """Every key of ``rows`` with scalar values, in order, headed by :func:`header`."""
    keys = list(
        dict.fromkeys(k for r in rows for k, v in r.items() if not isinstance(v, (dict, list)))
    )
    return tuple(
        (k, header(k), "{:.4g}" if any(isinstance(r.get(k), float) for r in rows) else "{}")
        for k in keys
    )


def header(key: str) -> str:
    """A column header with its unit from the key's suffix: ``tip_rms_mm`` -> ``tip rms [mm]``."""
    for suffix, unit in UNIT_SUFFIXES.items():
        if key.endswith(suffix):
            return f"{key[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return key.replace("_", " ")


def figure_files(folder: Path) -> list[Path]:
    """The folder's PNG figures.

    qpbench's own in :data:`CAPTIONS` order, then the others by name.
    """
    order = {name: i for i, name in enumerate(CAPTIONS)}
    return sorted(Path(folder).glob("*.png"), key=lambda p: (order.get(p.name, len(order)), p.name))


# ---------------------------------------------------------------- warnings and claims


def run_warnings(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The warning box's lines of a folder of runs (:func:`qpbench.report.notices.folder_alerts`):
    crashes, failed or held ticks and the safety warnings, a line shared by backends once."""
    return [alert.text for alert in folder_alerts(rows)]


def bench_warnings(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per backend of an instance benchmark that reported no success on some instances.

    No success: not found.
    """
    worst: dict[str, Mapping[str, Any]] = {}
    for r in rows:
        if r.get("found_rate", 100.0) < 100.0 and r["found_rate"] < worst.get(r["backend"], {}).get(
            "found_rate", 101
        ):
            worst[r["backend"]] = r
    return [
        f"{name}: no success reported on {100 - r['found_rate']:.1f}% of the {r['formulation']} "
        f"instances ({r['preset']}, {r['mode']}; its worst case)"
        for name, r in worst.items()
    ]


# ---------------------------------------------------------------- the page


STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 1400px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
.meta { color: #666; }
.warnings { background: #fdecea; border-left: 4px solid #d62728; padding: 0.5em 1em; }
.ok { background: #edf7ed; border-left: 4px solid #2ca02c; padding: 0.5em 1em; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #ddd; padding: 2px 6px; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; cursor: pointer; user-select: none; position: sticky; top: 0; white-space: normal;
     vertical-align: bottom; min-width: 3.5em; }
th[data-order="asc"]::after { content: " \\25B2"; } th[data-order="desc"]::after { content: " \\25BC"; }
td:first-child, th:first-child { text-align: left; }
tr.bad td { background: #fdecea; } td.flag { color: #b71c1c; font-weight: bold; }
td.agree { color: #1b7a1b; text-align: left; } td.disagree { color: #b71c1c; text-align: left; }
td.not-judged { color: #666; text-align: left; }
td small { color: #666; } .scroll { overflow-x: auto; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; }
pre { background: #f6f6f6; padding: 0.7em; overflow-x: auto; }
"""  # noqa: E501 (CSS kept byte-identical: committed report.html files regenerate unchanged)

#: Sorts a ``table.sortable`` by the clicked column: numbers as numbers, text as text, empty cells
#: last.
SCRIPT = """
function qpbenchCompare(x, y, ascending) {
  if (x === "" || y === "") { return (x === "") - (y === ""); }
  const a = Number(x), b = Number(y);
  const d = (isNaN(a) || isNaN(b)) ? x.localeCompare(y) : a - b;
  return ascending ? d : -d;
}
document.querySelectorAll("table.sortable").forEach(function (table) {
  const headers = table.tHead.rows[0].cells;
  Array.from(headers).forEach(function (th, column) {
    th.addEventListener("click", function () {
      const ascending = th.dataset.order !== "asc";
      Array.from(headers).forEach(function (h) { delete h.dataset.order; });
      th.dataset.order = ascending ? "asc" : "desc";
      const body = table.tBodies[0];
      const rows = Array.from(body.rows);
      rows.sort(function (r, s) {
        return qpbenchCompare(r.cells[column].dataset.v, s.cells[column].dataset.v, ascending);
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def folder_warnings(folder: Folder) -> list[str]:
    """The lines of the warning box: a bench's, a sweep's or the runs' own."""
    if folder.kind == "bench":
        return bench_warnings(folder.rows)
    if folder.kind == "sweep":
        return sweep_warnings(folder.rows)
    return run_warnings(folder.rows)


def no_warning(folder: Folder) -> str:
    """The box's line when there is nothing to warn about (a sweep's says what safe [%] counts)."""
    if folder.kind == "sweep":
        note = start_breach_note(folder.rows)
        line = "No crashes, failed ticks, RCM growth or runs unsafe past their start."
        return f"{line} {note}" if note else line
    return "No failed ticks, crashes, limit violations, breaches or unsafe runs."


def report_html(folder: Folder) -> str:
    """The whole page for ``folder`` (of :func:`read_folder`), as a string."""
    warning_box = (
        f'<div class="warnings" id="warnings"><b>Warnings</b><ul>'
        f"{''.join(f'<li>{esc(w)}</li>' for w in warnings)}</ul></div>"
        if (warnings := folder_warnings(folder))
        else f'<div class="ok" id="warnings">{esc(no_warning(folder))}</div>'
    )
    captions = BENCH_CAPTIONS if folder.kind == "bench" else None
    sections = [
        f"<h1>{esc(folder.title)}</h1>",
        f"<p class=meta>qpbench report of <code>{esc(folder.path)}</code>, written "
        f"{esc(time.strftime('%Y-%m-%d %H:%M'))}. Click a column header to sort.</p>",
        warning_box,
        f"<h2>Summary</h2>{table_html(folder.rows, folder.columns, 'summary')}",
        claims_html(folder.rows) if folder.kind == "compare" else "",
        floor_html(folder.floor, folder.rows) if folder.floor else "",
        warm_gain_html(folder.warm_gain) if folder.warm_gain else "",
        (f"<h2>Figures</h2>{figures_html(folder.figures, captions)}" if folder.figures else ""),
        f"<h2>Configuration</h2><pre>{esc(json.dumps(json_ready(folder.config), indent=2))}</pre>",
        settings_html(folder.settings),
        environment_html(folder.environment),
    ]
    return (
        "<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
        "<meta name=viewport content='width=device-width, initial-scale=1'>"
        f"<title>{esc(folder.title)}</title><style>{STYLE}</style></head>"
        f"<body>{''.join(sections)}<script>{SCRIPT}</script></body></html>\n"
    )


def write_report(folder: Path) -> Path:
    """Write ``folder/report.html`` (atomically) from the folder's files; return its path."""
    path = Path(folder) / "report.html"
    write_atomic(path, report_html(read_folder(folder)))
    return path
