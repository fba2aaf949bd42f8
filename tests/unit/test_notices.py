"""The warnings of a folder's runs: one line per thing to read, a line shared by backends once.

``qpbench.report.notices.folder_alerts``, which the terminal and report.html both print.
"""

from __future__ import annotations

import json
from pathlib import Path

from qpbench.report import notices

#: The first tick's velocity step of a QP backend on (22) from rest, as the safety metrics
#: record it: warned about, not unsafe.
STEP = {
    "ticks": 1000,
    "safe": True,
    "accel_violations": 1,
    "accel_violation_first_s": 0.0,
    "accel_max": 216.0,
    "accel_max_ratio": 19.6,
}


def run(backend, **values):
    return {"backend": backend, **STEP, **values}


def test_a_line_shared_by_backends_names_them_all_once():
    summaries = [run("a"), run("b"), run("c", accel_max=11.3, accel_max_ratio=1.03)]
    alerts = notices.folder_alerts(summaries)
    assert len(alerts) == 2 and not any(alert.alarm for alert in alerts)
    assert alerts[0].text.startswith("a, b: commanded acceleration above the robot's limit")
    assert alerts[1].text.startswith("c: commanded acceleration") and "1.03x" in alerts[1].text
    many = notices.folder_alerts([run(name) for name in "pqrst"])
    assert [alert.text.split(":")[0] for alert in many] == ["5 backends (p, q, r, s, t)"]


def test_unsafe_crashed_and_failed_runs_are_alarms_with_their_labels():
    summaries = [
        run("held", safe=False, held_ticks=12, held_first_s=0.5),
        run("also", safe=False, held_ticks=12, held_first_s=0.5),
        {"backend": "boom", "error": "Boom"},
        run("failed", failures=3, first_failure="infeasible (t = 0.1 s)"),
        run("odd", safe=False),
    ]
    texts = {alert.text.split(":")[0]: alert for alert in notices.folder_alerts(summaries)}
    assert texts["held, also UNSAFE"].alarm and "12 ticks held" in texts["held, also UNSAFE"].text
    assert texts["boom"] == notices.Alert("boom: run crashed: Boom", True)
    assert texts["failed"].alarm and "3 of 1000 ticks failed" in texts["failed"].text
    assert texts["odd UNSAFE"].text == "odd UNSAFE: unsafe run (safe = false)"


def test_the_committed_comparison_warns_once_for_the_first_step_of_every_qp_backend():
    rows = json.loads(
        (Path(__file__).parents[2] / "results" / "sinusoid-projected" / "summary.json").read_text()
    )
    alerts = notices.folder_alerts(rows)
    firsts = [a for a in alerts if "t = 0.000 s (max 216 rad/s^2" in a.text]
    assert len(firsts) == 1 and firsts[0].text.startswith("13 backends (")
    assert [a.alarm for a in alerts] == sorted((a.alarm for a in alerts), reverse=True)
