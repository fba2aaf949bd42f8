"""The per-backend statistics of a sweep, from the rows of ``sweep.csv``, and its verdicts.

What :mod:`qpbench.report.sweep_report` tabulates and draws, what ``report.html`` warns
about (:func:`sweep_warnings`) and ``qpbench sweep`` prints; no figure, no file.

A sweep from starts off the trocar (``random_start``) breaches ``safe`` at its
first tick whatever the controller does: each run starts above the RCM
threshold.  :func:`past_its_start` tells that start's own breach from the
controller's (``docs/sweep.md``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpbench.common.verdicts import UNSAFE
from qpbench.sim.safety import RCM_GROWTH_MM

Row = dict[str, Any]


def by_backend(rows: list[Row]) -> dict[str, list[Row]]:
    """The rows grouped by backend, backends in name order."""
    groups: dict[str, list[Row]] = {}
    for row in sorted(rows, key=lambda r: (r["backend"], r["seed"])):
        groups.setdefault(row["backend"], []).append(row)
    return groups


def values(rows: list[Row], key: str) -> np.ndarray:
    """The non-null values of ``key`` (float array)."""
    return np.array([row[key] for row in rows if row.get(key) is not None], dtype=float)


def converged(row: Row) -> bool:
    """Whether the run finished within both thresholds (``convergence_time_s`` not null)."""
    return not row.get("error") and row.get("convergence_time_s") is not None


def rcm_grew(row: Row) -> bool:
    """Whether the shaft went further from the trocar than it started, by more than 0.5 mm.

    ``rcm_max_mm > start_rcm_mm + RCM_GROWTH_MM`` (:data:`qpbench.sim.safety.RCM_GROWTH_MM`):
    a start off the trocar breaches ``safe`` by itself (``docs/harness.md``); this asks
    whether the approach made it worse (a velocity step the plant cannot follow, say).
    """
    start, peak = row.get("start_rcm_mm"), row.get("rcm_max_mm")
    if row.get("error") or start is None or peak is None:
        return False
    return peak > start + RCM_GROWTH_MM


def backend_stats(rows: list[Row]) -> list[Row]:
    """One line per backend: counts, rates (%) and percentiles of the key distributions."""
    lines = []
    for name, group in by_backend(rows).items():
        n = len(group)
        line: Row = {
            "backend": name,
            "runs": n,
            "crashed": sum(bool(r.get("error")) for r in group),
            "converged_pct": 100.0 * sum(map(converged, group)) / n,
            "safe_pct": _rate(group, "safe"),
            "safe_past_start_pct": (
                100.0 * sum(map(past_its_start, group)) / n
                if any(r.get("safe") is not None for r in group)
                else None
            ),
            "rcm_grew_pct": 100.0 * sum(map(rcm_grew, group)) / n,
            "clean_pct": 100.0 * sum(converged(r) and not rcm_grew(r) for r in group) / n,
            "failed_tick_runs": sum((r.get("failures") or 0) > 0 for r in group),
        }
        if line["crashed"]:  # what report.html warns about
            line["error"] = f"{line['crashed']} of {n} runs crashed (report.md lists them)"
        for key, stat, q in (
            ("convergence_time_s", "median", 50),
            ("convergence_time_s", "p90", 90),
            ("convergence_time_s", "max", 100),
            ("tip_max_mm", "median", 50),
            ("tip_max_mm", "max", 100),
            ("rcm_max_mm", "median", 50),
            ("rcm_max_mm", "max", 100),
            ("tip_rms_steady_mm", "p95", 95),
            ("rcm_rms_steady_mm", "p95", 95),
        ):
            data = values(group, key)
            line[f"{key}_{stat}"] = float(np.percentile(data, q)) if data.size else None
        lines.append(line)
    return lines


#: Columns of the per-backend table: (key of :func:`backend_stats`, header, format).
STAT_COLUMNS = (
    ("backend", "backend", "{}"), ("runs", "runs", "{}"), ("crashed", "crashed", "{}"),
    ("converged_pct", "converged [%]", "{:.1f}"), ("safe_pct", "safe [%]", "{:.1f}"),
    ("safe_past_start_pct", "safe past its start [%]", "{:.1f}"),
    ("rcm_grew_pct", "RCM grew [%]", "{:.1f}"),
    ("clean_pct", "converged, RCM not grown [%]", "{:.1f}"),
    ("failed_tick_runs", "runs w/ failed ticks", "{}"),
    ("convergence_time_s_median", "conv. median [s]", "{:.3f}"),
    ("convergence_time_s_p90", "conv. p90 [s]", "{:.3f}"),
    ("convergence_time_s_max", "conv. max [s]", "{:.3f}"),
    ("tip_max_mm_median", "tip max median [mm]", "{:.2f}"),
    ("tip_max_mm_max", "tip max max [mm]", "{:.2f}"),
    ("rcm_max_mm_median", "RCM max median [mm]", "{:.2f}"),
    ("rcm_max_mm_max", "RCM max max [mm]", "{:.2f}"),
    ("tip_rms_steady_mm_p95", "tip steady RMS p95 [mm]", "{:.4f}"),
    ("rcm_rms_steady_mm_p95", "RCM steady RMS p95 [mm]", "{:.4f}"),
)  # fmt: skip
#: The columns ``qpbench sweep`` prints: the verdicts and the convergence time.
TERMINAL_COLUMNS = tuple(
    c for c in STAT_COLUMNS if not c[0].startswith(("tip_", "rcm_max", "rcm_rms"))
)


def past_its_start(row: Row) -> bool:
    """Whether the run is safe but for the offset it started with.

    Safe (``safe``), or unsafe only because its first ticks were above the
    RCM threshold: the breach began at t = 0 (``rcm_breach_first_s``), the
    run converged (so the RCM stayed below the threshold from then on: the
    convergence bound is the safety threshold, ``docs/harness.md``), the RCM
    never exceeded its start by more than 0.5 mm (:func:`rcm_grew`), no tick
    was held and no command broke a joint limit.
    """
    if row.get("error") or row.get("safe") is None:
        return False
    if row["safe"]:
        return True
    return bool(
        row.get("rcm_breach_first_s") == 0.0
        and converged(row)
        and not rcm_grew(row)
        and not row.get("held_ticks")
        and not row.get("command_violations")
    )


def sweep_warnings(stats: list[Row]) -> list[str]:
    """One line per backend of :func:`backend_stats` with a run to read about.

    Crashed runs, runs with failed (held) ticks, runs that did not converge,
    whose RCM grew, or that were unsafe past their start (``BACKEND UNSAFE``).
    A breach by the start alone is not warned about (:func:`past_its_start`).
    """
    lines = []
    for s in stats:
        name, n = s["backend"], s["runs"]
        if s.get("error"):  # the crashed runs, counted by backend_stats
            lines.append(f"{name}: {s['error']}")
        if s["failed_tick_runs"]:
            lines.append(f"{name}: {s['failed_tick_runs']} of {n} runs with failed (held) ticks")
        if s["converged_pct"] < 100.0:
            lines.append(f"{name}: {100.0 - s['converged_pct']:.1f} % of runs did not converge")
        if s["rcm_grew_pct"]:
            lines.append(
                f"{name}: the RCM grew in {s['rcm_grew_pct']:.1f} % of runs (the approach pushed "
                "the shaft further off the trocar than it started)"
            )
        if s.get("safe_past_start_pct") is not None and s["safe_past_start_pct"] < 100.0:
            lines.append(
                f"{name} {UNSAFE}: {100.0 - s['safe_past_start_pct']:.1f} % of runs unsafe past "
                "their start"
            )
    return lines


def start_breach_note(stats: list[Row]) -> str | None:
    """What ``safe [%]`` counts where it is below ``safe past its start [%]``, else None."""
    gaps = [
        s
        for s in stats
        if s.get("safe_pct") is not None and s["safe_pct"] < s["safe_past_start_pct"]
    ]
    if not gaps:
        return None
    return (
        "The column safe [%] counts the starts' own breach: "
        + ", ".join(
            f"{s['backend']} {s['safe_past_start_pct'] - s['safe_pct']:.1f} %" for s in gaps
        )
        + " of runs start above the RCM threshold and are safe past it (docs/sweep.md)."
    )


def _rate(rows: list[Row], key: str) -> float | None:
    """% of ``rows`` whose ``key`` is true; None if no row has the key."""
    flags = [row[key] for row in rows if row.get(key) is not None]
    return 100.0 * sum(map(bool, flags)) / len(rows) if flags else None
