"""Whose fault is an unsafe run: the controller's or the plant's (from its floor record).

:func:`verdict` classifies one run with its floor record
(:mod:`qpbench.experiments.floor`): ``controller`` when the controller is
unsafe on the kinematic plant too, ``plant`` when it is safe there.
:func:`scenario_summary` names a stress scenario ``plant-limited`` when no
backend is safe on it and some are unsafe only through the plant, with the
floors (RCM max on each plant, the best run's); :func:`headline` is its one line.
"""

from __future__ import annotations

import collections
from collections.abc import Mapping, Sequence
from typing import Any

from qpbench.common import files

#: The runs of a floor, in table order, with their column headers.
PARTS = {
    "kinematic": "kinematic",
    "dynamic_replay": "dynamic, open loop",
    "stiff_replay": "stiff, open loop",
    "stiff_closed_loop": "stiff, closed loop",
}
#: Verdicts of a run (:func:`verdict`), and labels of a scenario (:func:`scenario_label`).
VERDICTS = ("safe", "controller", "plant")
LABELS = ("safe", "plant-limited", "controller", "mixed", "unclassified")


def verdict(run: Mapping[str, Any] | None, record: Mapping[str, Any] | None) -> str | None:
    """``safe``, ``controller`` or ``plant`` for a run summary and its floor record.

    An unsafe run is the controller's when the controller is unsafe on the
    kinematic plant too (its own commands lose the trocar, break a limit or
    hold with perfect tracking), the plant's when it is safe there.  A
    crashed run, or an unsafe one without a floor (or with a crashed one),
    has no verdict: None.
    """
    if run is None or run.get("error") or "safe" not in run:
        return None
    if run["safe"]:
        return "safe"
    if record is None or record.get("error") or not record.get("kinematic"):
        return None
    return "controller" if not record["kinematic"]["safe"] else "plant"


def reason(run: Mapping[str, Any], record: Mapping[str, Any] | None) -> str:
    """A line on why :func:`verdict` says what it says, with the numbers."""
    what = verdict(run, record)
    if what is None:
        return "no floor recorded" if not run.get("error") else "run crashed"
    if what == "safe":
        return f"safe (RCM max {_mm(run.get('rcm_max_mm'))})"
    assert record is not None  # verdict() says "controller" or "plant" only with a record
    kin = record["kinematic"]
    if what == "controller":
        return "unsafe on the kinematic plant too: " + ", ".join(_faults(kin))
    parts = [
        f"safe on the kinematic plant (RCM max {_mm(kin['rcm_max_mm'])}), "
        f"{_mm(run.get('rcm_max_mm'))} on this plant"
    ]
    for key in ("dynamic_replay", "stiff_replay", "stiff_closed_loop"):
        part = record.get(key)
        if part:
            parts.append(
                f"{PARTS[key]} {_mm(part['rcm_max_mm'])}{'' if part['safe'] else ' (unsafe)'}"
            )
    return "; ".join(parts)


def _faults(summary: Mapping[str, Any]) -> list[str]:
    """What made a run unsafe: RCM breach, held ticks, limit violations (``safety_metrics``)."""
    faults = []
    if summary.get("rcm_breach_s"):
        faults.append(
            f"RCM max {_mm(summary['rcm_max_mm'])} "
            f"({summary['rcm_breach_s']:.3f} s beyond the bound)"
        )
    if summary.get("held_ticks"):
        faults.append(f"{summary['held_ticks']} held ticks")
    if summary.get("limit_violations"):
        faults.append(f"{summary['limit_violations']} ticks beyond a joint limit")
    return faults or ["unsafe"]


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g} mm"


def scenario_label(verdicts: Sequence[str | None], unsafe: int) -> str:
    """What limits a scenario, from its runs' verdicts (``unsafe`` of them unsafe).

    ``safe``: every run is; ``plant-limited``: no run is safe and some are
    unsafe only through the plant (a controller that keeps the trocar on a
    perfect robot does not on this one); ``controller``: every unsafe run is
    the controller's; ``unclassified``: an unsafe run has no floor; ``mixed``:
    some run is safe and some other unsafe through the plant (that plant can
    be handled: the failing controllers are less robust to it).
    """
    counts = collections.Counter(verdicts)
    if unsafe == 0:
        return "safe"
    if counts["controller"] + counts["plant"] < unsafe:
        return "unclassified"
    if counts["plant"] and not counts["safe"]:
        return "plant-limited"
    return "controller" if not counts["plant"] else "mixed"


def scenario_summary(
    runs: Sequence[Mapping[str, Any]], records: Mapping[str, Mapping[str, Any]]
) -> dict[str, Any]:
    """The floor summary of one compare folder: its label, the verdict of each run, and the floors.

    ``floors`` are RCM maxima (mm): over the runs the plant limits (else over
    the controller's unsafe runs that breached the trocar: a run unsafe only
    by held ticks or a limit, e.g. a robot held still, says nothing of the
    RCM the plants allow), the smallest of each plant's: ``kinematic``,
    ``dynamic`` (the closed-loop runs themselves), and each floor run of
    :data:`PARTS`; ``floor_runs`` says over which runs.
    """
    rows: dict[str, dict[str, Any]] = {}
    for run in runs:
        record = records.get(run["backend"])
        rows[run["backend"]] = {
            "verdict": verdict(run, record),
            "reason": reason(run, record),
            "rcm_max_mm": run.get("rcm_max_mm"),
            "safe": run.get("safe"),
            **{k: (record or {}).get(k) for k in PARTS},
        }
    unsafe = sum(1 for run in runs if run.get("safe") is False and not run.get("error"))
    label = scenario_label([row["verdict"] for row in rows.values()], unsafe)
    breached = {run["backend"] for run in runs if _breached(run)}
    chosen = [name for name, row in rows.items() if row["verdict"] == "plant"] or [
        name for name, row in rows.items() if row["verdict"] == "controller" and name in breached
    ]
    floors = {"dynamic": _smallest(rows[name]["rcm_max_mm"] for name in chosen)}
    for part in PARTS:
        floors[part] = _smallest((rows[name][part] or {}).get("rcm_max_mm") for name in chosen)
    tally = collections.Counter(row["verdict"] for row in rows.values())
    counts = {v: tally[v] for v in VERDICTS}
    stiff = next((r["stiff"] for r in records.values() if r.get("stiff")), None)
    return files.json_ready(
        {
            "label": label,
            "headline": headline(label, counts, unsafe, floors, stiff),
            "counts": counts,
            "unsafe": unsafe,
            "floors": floors,
            "floor_runs": chosen,
            "stiff": stiff,
            "runs": rows,
        }
    )


def headline(
    label: str,
    counts: Mapping[str, int],
    unsafe: int,
    floors: Mapping[str, float | None],
    stiff: Mapping[str, Any] | None,
) -> str:
    """One sentence saying what limits the scenario (:func:`scenario_label`), with its floors."""
    if label == "safe":
        return "Every run is safe."
    if label == "unclassified":
        missing = unsafe - counts["controller"] - counts["plant"]
        return (
            f"{missing} of {unsafe} unsafe runs have no floor "
            "(qpbench stress without --no-floor computes them)."
        )
    if label == "controller":
        return (
            f"The controllers' fault: each of the {unsafe} unsafe runs is unsafe on the kinematic "
            "plant too "
            "(perfect tracking of its own commands)."
        )
    kp = f"{max(stiff['kp']):g} Nm/rad" if stiff else "stiff"
    numbers = (
        f"floors (RCM max, best of those runs): kinematic {_mm(floors.get('kinematic'))}, "
        f"this plant {_mm(floors.get('dynamic'))} (open loop {_mm(floors.get('dynamic_replay'))}), "
        f"stiff joints ({kp}) open loop {_mm(floors.get('stiff_replay'))}"
    )
    if floors.get("stiff_closed_loop") is not None:
        numbers += f", closed loop {_mm(floors['stiff_closed_loop'])}"
    if label == "plant-limited":
        return (
            f"Plant-limited: no backend is safe, and {counts['plant']} of the {unsafe} unsafe runs "
            "keep the "
            f"trocar on the kinematic plant; {numbers}."
        )
    return (
        f"Mixed: {counts['safe']} safe, {counts['plant']} unsafe through the plant "
        "(which the safe ones "
        f"handle), {counts['controller']} the controllers' fault; {numbers}."
    )


def _smallest(values: Any) -> float | None:
    finite = [v for v in values if v is not None]
    return min(finite) if finite else None


def _breached(run: Mapping[str, Any]) -> bool:
    """Whether the run's RCM maximum exceeds its safety threshold (``rcm_safety_mm``)."""
    rcm, threshold = run.get("rcm_max_mm"), run.get("rcm_safety_mm")
    return rcm is not None and (threshold is None or rcm > threshold)
