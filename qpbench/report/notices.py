"""The warnings a user must read about the runs of a folder: the terminal's and report.html's.

One line per crashed run, per run whose ticks failed without a hold, and per
breach (:func:`qpbench.sim.safety.warnings_of`), labelled ``BACKEND`` or
``BACKEND UNSAFE`` (:func:`qpbench.sim.safety.warning_label`); a line that
several backends share word for word (the first tick's velocity step of
every QP backend on (22), say) is written once, naming them all.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from qpbench.sim.safety import Notice, warning_label, warnings_of

#: Beyond this many backends a shared line names them after their count.
LISTED = 3


class Alert(NamedTuple):
    """One line to read: its text (labelled) and whether it is shown as an alarm (red)."""

    text: str
    alarm: bool


def run_notices(summary: Mapping[str, Any]) -> list[tuple[str, bool, bool]]:
    """``(text, unsafe, alarm)`` for each thing to read about one run, unlabelled.

    ``unsafe``: the notice makes the run unsafe (the label says ``UNSAFE``);
    ``alarm``: red (unsafe, crashed or failed).
    """
    if summary.get("error"):
        return [(f"run crashed: {summary['error']}", False, True)]
    lines: list[tuple[str, bool, bool]] = []
    if summary.get("failures") and not summary.get("held_ticks"):  # else warnings_of says it
        first = f" (first: {summary['first_failure']})" if summary.get("first_failure") else ""
        text = (
            f"{summary['failures']} of {summary.get('ticks', '?')} ticks failed and held the "
            f"robot{first}"
        )
        lines.append((text, False, True))
    notices = warnings_of(dict(summary))
    lines += [(n.text, n.unsafe, n.unsafe) for n in notices]
    if summary.get("safe") is False and not any(n.unsafe for n in notices):
        lines.append(("unsafe run (safe = false)", True, True))
    return lines


def folder_alerts(summaries: Sequence[Mapping[str, Any]]) -> list[Alert]:
    """The lines of ``summaries``, alarms first, else in order of first appearance, each shared
    line once.

    A line is ``NAMES: text`` (``NAMES UNSAFE: text`` where it makes the runs unsafe);
    ``NAMES`` is the backend, up to :data:`LISTED` names, or ``N backends (a, b, ...)``.
    """
    shared: dict[tuple[str, bool, bool], list[str]] = {}
    for summary in summaries:
        for key in run_notices(summary):
            shared.setdefault(key, []).append(str(summary.get("backend", "?")))
    lines = []
    for (text, unsafe, alarm), names in shared.items():
        who = (
            ", ".join(names)
            if len(names) <= LISTED
            else f"{len(names)} backends ({', '.join(names)})"
        )
        lines.append(Alert(f"{warning_label(who, Notice(text, unsafe))}: {text}", alarm))
    return sorted(lines, key=lambda alert: not alert.alarm)  # the alarms first, else in order
