"""A comparison's folder rendered: ``summary.{csv,json,md}``, the figures and ``report.html``.

:func:`render` reads the records of the folder's configuration
(:class:`qpbench.experiments.folders.ResultFolder`; records of another
configuration are left out, and named), writes the summaries
(:mod:`qpbench.report.tables`), each backend's settings in force
(``settings.json``), the checksum of the non-timing results into
``environment.json`` (:func:`qpbench.experiments.environment.record_checksum`),
the paper's figures from the stored series (:mod:`qpbench.report.figures`) and
the page (:mod:`qpbench.report.html`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench.common.files import writable_folder, write_json
from qpbench.experiments import folders
from qpbench.experiments.environment import record_checksum
from qpbench.experiments.folders import FolderLock
from qpbench.report import html
from qpbench.report.tables import write_summaries


#: What ``qpbench report`` re-renders, by what it recognises each folder (docs/cli.md).
NOT_A_RESULT_FOLDER = (
    "qpbench report takes a compare (runs/), bench (aggregate.json), sweep (sweep.csv) or stress "
    "suite (stress.json) folder"
)


@dataclass(frozen=True)
class Rendered:
    """What :func:`render` wrote: the summaries (table order), the title, and the runs left out."""

    summaries: list[dict[str, Any]]
    title: str
    left_out: list[str]


def render(out: str | Path) -> Rendered:
    """Write ``summary.{csv,json,md}``, the figures and ``report.html`` of a comparison's folder.

    Only runs of the folder's configuration (``config.json``) are summarized;
    the others are named in ``left_out``.  Takes the folder's lock.
    """
    out = Path(out)
    if not out.is_dir():
        what = "a file, not a folder" if out.exists() else "no such folder"
        raise ValueError(f"{out}: {what}; {NOT_A_RESULT_FOLDER}")
    if not (out / "runs").is_dir():
        inner = sorted(p.name for p in out.iterdir() if (p / "runs").is_dir())
        hint = (
            f" (it holds compare folders, {', '.join(inner[:3])}{', ...' if inner[3:] else ''}: "
            "a stress suite without stress.json, unfinished? `qpbench stress --out` it again)"
            if inner
            else ""
        )
        raise ValueError(
            f"{out} holds no finished runs (expected {out / 'runs'}/<backend>/<seed>.json); "
            f"{NOT_A_RESULT_FOLDER}{hint}"
        )
    writable_folder(out)
    with FolderLock(out):
        return render_locked(out)


def _difference(config: dict[str, Any], record: Any) -> str | None:
    """How a left-out run's configuration (its record's) differs from the folder's."""
    return folders.difference(config, record or {}, (), ("in config.json", "in its record"))


def render_locked(out: Path) -> Rendered:
    """:func:`render` under a lock already held."""
    config = json.loads((out / "config.json").read_text()) if (out / "config.json").exists() else {}
    records = folders.load_records(out)
    ours = [r for r in records if r.get("config") == config]
    summaries = [
        {k: v for k, v in r.items() if k not in ("config", "order", "worker")} for r in ours
    ]
    others = [r for r in records if r.get("config") != config]
    left_out = [r.get("backend", "?") for r in others]
    if not summaries:
        why = ", ".join(
            f"{r.get('backend', '?')} ({_difference(config, r.get('config'))})" for r in others
        )
        raise ValueError(
            f"{out} holds no finished runs of its configuration"
            + (f" ({len(others)} of another configuration: {why})" if others else "")
        )
    title = (
        f"{config.get('problem', out.name)} ({config.get('formulation', '?')}, "
        f"{config.get('plant', '?')} plant)"
    )
    settings = {
        s["backend"]: s.pop("effective_settings") for s in summaries if "effective_settings" in s
    }
    write_summaries(out, summaries, title)
    if settings:
        write_json(out / "settings.json", settings)
    record_checksum(out, summaries, "summary.json")
    series = {}
    for summary in summaries:
        path = folders.series_path(out, summary["backend"], summary.get("seed", 0))
        if path.exists():
            series[summary["backend"]] = folders.read_series(path)
    if series:
        from qpbench.report.compare_figures import (
            write_figures,
        )  # matplotlib only when there is something to draw

        write_figures(out, series, summaries)
    html.write_report(out)
    return Rendered(summaries, title, left_out)
