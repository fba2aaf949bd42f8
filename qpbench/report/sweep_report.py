"""The report of a sweep folder: ``report.md`` and figures, from the rows of ``sweep.csv``.

Per backend: how many runs converged (tip and RCM errors below 1 mm to the
end, ``docs/harness.md``) and, when the summaries carry the ``safe`` key,
how many were safe; the distribution of the convergence time, of the tip
and RCM maxima and of the steady errors; and the worst seeds, each with the
``qpbench run`` command that repeats it.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from qpbench.report.axes import explain_empty, scale_axis
from qpbench.report.figures import save, subplots
from qpbench.report import html as html_report
from qpbench.report.tables import format_cell
from qpbench.common.files import read_csv, write_atomic, write_json
from qpbench.common.verdicts import CONVERGED, NOT_CONVERGED
from qpbench.experiments.environment import record_checksum
from qpbench.report.sweep_stats import (
    STAT_COLUMNS, Row, backend_stats, by_backend, converged, values,
)  # fmt: skip

#: Worst seeds listed per backend.
WORST = 5
#: Error distributions shown: (row key, label).
ERROR_KEYS = (
    ("tip_max_mm", "tip error, maximum [mm]"), ("rcm_max_mm", "RCM error, maximum [mm]"),
    ("tip_rms_steady_mm", "tip error, steady RMS [mm]"),
    ("rcm_rms_steady_mm", "RCM error, steady RMS [mm]"),
)  # fmt: skip


def badness(row: Row) -> tuple:
    """Sort key, worst first when reversed.

    Crashed, not converged, failed ticks, late, large RCM excursion.
    """
    late = row.get("convergence_time_s")
    return (
        bool(row.get("error")),
        late is None,
        row.get("failures") or 0,
        late or 0.0,
        row.get("rcm_max_mm") or 0.0,
    )


def worst(rows: list[Row], count: int = WORST) -> list[Row]:
    """The ``count`` worst rows of each backend (:func:`badness`)."""
    return [
        row
        for group in by_backend(rows).values()
        for row in sorted(group, key=badness, reverse=True)[:count]
    ]


def reproduce_command(config: Row, row: Row) -> str:
    """The ``qpbench run`` command that repeats the run of ``row``.

    Same start, backend, plant, duration.
    """
    return (
        f"qpbench run {config['scenario']} --solver {row['backend']} --seed {row['seed']} "
        f"--duration {config['duration_s']:g} --plant {config['plant']} --formulation "
        f"{config['formulation']}"
    )


def markdown(lines: list[Row], columns: tuple[tuple[str, str, str], ...]) -> str:
    """A GitHub Markdown table of ``lines`` (null cells as ``-``)."""
    out = [
        "| " + " | ".join(h for _, h, _ in columns) + " |",
        "|" + "|".join("---" for _ in columns) + "|",
    ]
    out += [
        "| " + " | ".join(format_cell(line.get(k), f) for k, _, f in columns) + " |"
        for line in lines
    ]
    return "\n".join(out) + "\n"


def report_text(rows: list[Row], config: Row) -> str:
    """``report.md``: the configuration, the per-backend table, the figures and the worst seeds."""
    seeds = sorted({row["seed"] for row in rows})
    lines = [
        f"# Sweep: {config['problem']} ({config['formulation']}, {config['plant']} plant, "
        f"{config['duration_s']:g} s)",
        "",
        f"{len(rows)} runs: {len(by_backend(rows))} backends x {len(seeds)} seeds ({seeds[0]} .. "
        f"{seeds[-1]}), scenario `{config['scenario']}` (sha256 {config['scenario_sha256'][:12]}).",
        "A run has converged when the tip and RCM errors stay below 1 mm from some tick to the end "
        "(the RCM's beyond the formulation's tolerance, `rcm_radius_mm`: r + 1 mm for `vfi`); "
        "steady errors are over those ticks (`docs/harness.md`).",
        "",
        markdown(backend_stats(rows), STAT_COLUMNS),
        "![success](sweep_success.png)\n![convergence](sweep_convergence_cdf.png)\n"
        "![errors](sweep_errors.png)\n![start](sweep_start.png)\n",
        f"## Worst seeds ({WORST} per backend)",
        "",
        "Crashed first, then not converged, most failed ticks, latest convergence, largest RCM "
        "maximum.",
        "",
    ]
    for row in worst(rows):
        outcome = (
            row.get("error")
            or row.get("first_failure")
            or (
                NOT_CONVERGED
                if row.get("convergence_time_s") is None
                else f"{CONVERGED} at {row['convergence_time_s']:.3f} s"
            )
        )
        lines.append(
            f"- {row['backend']}, seed {row['seed']}: start tip "
            f"{format_cell(row.get('start_tip_mm'), '{:.1f}')} mm, RCM "
            f"{format_cell(row.get('start_rcm_mm'), '{:.1f}')} mm; {outcome}; tip max "
            f"{format_cell(row.get('tip_max_mm'), '{:.2f}')} mm, RCM max "
            f"{format_cell(row.get('rcm_max_mm'), '{:.2f}')} mm, failed ticks "
            f"{format_cell(row.get('failures'), '{}')}  \n  `{reproduce_command(config, row)}`"
        )
    return "\n".join(lines) + "\n"


def success_figure(rows: list[Row]) -> Figure:
    """Bars per backend, in %.

    Converged, safe and safe past its start (if recorded), free of failed ticks, RCM not grown
    (:func:`qpbench.report.sweep_stats.rcm_grew`).
    """
    stats = backend_stats(rows)
    bars = [("converged", [s["converged_pct"] for s in stats])]
    if any(s["safe_pct"] is not None for s in stats):
        bars.append(("safe", [s["safe_pct"] or 0.0 for s in stats]))
        bars.append(("safe past its start", [s["safe_past_start_pct"] or 0.0 for s in stats]))
    bars.append(
        ("no failed tick", [100.0 * (1 - s["failed_tick_runs"] / s["runs"]) for s in stats])
    )
    bars.append(("RCM did not grow", [100.0 - s["rcm_grew_pct"] for s in stats]))
    fig, ax = subplots(figsize=(max(6.5, 1.5 * len(stats) + 3.5), 3.8), layout="constrained")
    x, width = np.arange(len(stats)), 0.8 / len(bars)
    for i, (label, heights) in enumerate(bars):
        drawn = ax.bar(x + (i - (len(bars) - 1) / 2) * width, heights, width, label=label)
        ax.bar_label(drawn, fmt="%.0f", fontsize=6.5, padding=1)  # a 0 % bar reads as 0
    ax.set_xticks(
        x, [f"{s['backend']}\n({s['runs']} starts)" for s in stats], rotation=20, ha="right"
    )
    ax.set(ylabel="% of runs", ylim=(0, 110), title="Success over each backend's starts")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside, over no bar
    return fig


def convergence_figure(rows: list[Row]) -> Figure:
    """CDF of the convergence time over all runs of a backend.

    It ends at the converged fraction.
    """
    fig, ax = subplots(figsize=(7, 4), layout="constrained")
    for name, group in by_backend(rows).items():
        times = np.sort(values(group, "convergence_time_s"))
        ax.step(
            np.concatenate([[0.0], times]),
            np.arange(times.size + 1) / len(group),
            where="post",
            label=name,
        )
    ax.set(
        xlabel="convergence time [s]",
        ylabel="fraction of runs converged",
        ylim=(0, 1.02),
        title="Convergence time (CDF over all runs)",
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    if not any(converged(row) for row in rows):
        explain_empty(ax, f"no run {CONVERGED}: every curve stays at 0")
    return fig


def errors_figure(rows: list[Row]) -> Figure:
    """Empirical CDFs of the tip and RCM maxima and steady RMS errors, per backend.

    Log x axes where a panel's values span a decade, else linear from zero
    (:func:`~qpbench.report.figures.scale_axis`); a panel without values
    (steady errors where no run converged) says why.
    """
    fig, axes = subplots(2, 2, figsize=(10, 6.5), layout="constrained")
    for ax, (key, label) in zip(axes.flat, ERROR_KEYS):
        drawn = []
        for name, group in by_backend(rows).items():
            data = np.sort(np.maximum(values(group, key), 1e-6))
            if data.size:
                ax.step(data, np.arange(1, data.size + 1) / len(group), where="post", label=name)
                drawn.append(data)
        if scale_axis(ax, "x", np.concatenate(drawn) if drawn else []):
            ax.xaxis.set_minor_formatter(NullFormatter())  # labelled minor ticks overlap
        if not drawn:
            explain_empty(ax, _no_errors(key))
        ax.set(xlabel=label, ylabel="fraction of runs", ylim=(0, 1.02))
        ax.grid(True, which="both", alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("Error distributions (steady: converged runs only)")
    return fig


def _no_errors(key: str) -> str:
    """Why a panel of :func:`errors_figure` has no value."""
    if "steady" in key:
        return f"no run {CONVERGED}: steady errors are taken from the convergence tick on"
    return "no run recorded this error (every run crashed)"


def start_figure(rows: list[Row]) -> Figure:
    """Convergence time against the initial tip error.

    Runs that did not converge on the top line.
    """
    fig, ax = subplots(figsize=(7, 4), layout="constrained")
    top = max([r["duration_s"] for r in rows] + [1.0])
    for i, (name, group) in enumerate(by_backend(rows).items()):
        color = matplotlib.colormaps["tab10"](i % 10)
        ok = [r for r in group if converged(r)]
        bad = [r for r in group if not converged(r) and r.get("start_tip_mm") is not None]
        ax.scatter(
            values(ok, "start_tip_mm"),
            values(ok, "convergence_time_s"),
            s=6,
            color=color,
            label=name,
        )
        ax.scatter(
            values(bad, "start_tip_mm"), np.full(len(bad), top), s=18, marker="x", color=color
        )
    ax.axhline(top, color="grey", lw=0.5)
    ax.set(
        xlabel="initial tip error [mm]",
        ylabel="convergence time [s]",
        title=f"Start against convergence (x at {top:g} s: {NOT_CONVERGED})",
    )
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, markerscale=2)
    if not values(rows, "start_tip_mm").size:
        explain_empty(ax, "no start recorded (start_tip_mm): the rows predate it or all crashed")
    return fig


FIGURES = {
    "sweep_success.png": success_figure,
    "sweep_convergence_cdf.png": convergence_figure,
    "sweep_errors.png": errors_figure,
    "sweep_start.png": start_figure,
}


def write_report(out: Path, rows: list[Row], config: Row) -> list[Path]:
    """Write ``report.md``, :data:`FIGURES`, ``summary.json`` and ``report.html``.

    ``summary.json`` by :func:`backend_stats`.

    Every file atomically; ``report.html`` is :func:`qpbench.report.html.write_report` of the folder
    (its summary table is ``summary.json``), with each backend's settings in force
    (``settings.json``) and the checksum of the runs' non-timing values (``environment.json``).
    Returns the paths.
    """
    write_atomic(out / "report.md", report_text(rows, config))
    for filename, make in FIGURES.items():
        save(make(rows), out / filename)
    write_json(out / "summary.json", backend_stats(rows))
    settings = {r["backend"]: r["effective_settings"] for r in rows if "effective_settings" in r}
    if settings:
        write_json(out / "settings.json", settings)
    runs = [{k: v for k, v in r.items() if k not in ("config", "effective_settings")} for r in rows]
    record_checksum(out, runs, "the runs of sweep.csv")
    return [
        out / "report.md",
        *(out / filename for filename in FIGURES),
        out / "summary.json",
        html_report.write_report(out),
    ]


def rewrite_report(out: Path) -> list[Path]:
    """:func:`write_report` again from the folder's ``sweep.csv`` and ``config.json``.

    ``qpbench report`` calls it: a sweep folder of an older version gets
    today's report without running anything again (the CSV holds every row).
    """
    out = Path(out)
    config = json.loads((out / "config.json").read_text())
    return write_report(out, read_csv(out / "sweep.csv"), config)
