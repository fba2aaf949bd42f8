"""The sweep's verdicts: a start off the trocar breaches by itself, the controller is not blamed.

``qpbench.report.sweep_stats``: ``past_its_start``, the table's ``safe past its start [%]``,
and what report.html's warning box says of a sweep folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qpbench.report import html
from qpbench.report.sweep_stats import backend_stats, past_its_start, sweep_warnings

#: A run from 5 mm off the trocar that came within 1 mm at 0.3 s and converged at 0.6 s.
START_BREACH = {
    "backend": "b",
    "seed": 0,
    "start_rcm_mm": 5.0,
    "rcm_max_mm": 5.0,
    "convergence_time_s": 0.6,
    "safe": False,
    "rcm_breach_s": 0.3,
    "rcm_breach_first_s": 0.0,
    "held_ticks": 0,
    "command_violations": 0,
    "failures": 0,
}


@pytest.mark.parametrize(
    "change, past",
    [
        ({}, True),
        ({"safe": True, "rcm_breach_s": 0.0, "rcm_breach_first_s": None}, True),
        ({"rcm_breach_first_s": 0.25}, False),  # left and came back: the controller's
        ({"rcm_max_mm": 5.6}, False),  # pushed the shaft further off than it started
        ({"convergence_time_s": None}, False),  # may have breached at the end
        ({"held_ticks": 3}, False),
        ({"command_violations": 1}, False),
        ({"error": "crashed"}, False),
    ],
)
def test_a_breach_is_the_start_s_only_from_t_0_without_growth_on_a_converged_run(change, past):
    assert past_its_start({**START_BREACH, **change}) is past


def test_the_table_and_the_warning_box_tell_the_start_s_breach_from_the_controller_s():
    rows = [{**START_BREACH, "seed": k} for k in range(3)]
    rows.append({**START_BREACH, "seed": 3, "safe": True, "rcm_breach_first_s": None})
    (stats,) = backend_stats(rows)
    assert (stats["safe_pct"], stats["safe_past_start_pct"]) == (25.0, 100.0)
    assert sweep_warnings([stats]) == []
    folder = html.Folder(Path("sweep"), "sweep", "sweep", [stats], html.STAT_COLUMNS, figures=[])
    page = html.report_html(folder)
    assert "75.0 % of runs start above the RCM threshold" in page
    assert 'class="warnings"' not in page

    rows[1] = {**rows[1], "held_ticks": 2}
    (stats,) = backend_stats(rows)
    assert stats["safe_past_start_pct"] == 75.0
    assert sweep_warnings([stats]) == ["b UNSAFE: 25.0 % of runs unsafe past their start"]
    page = html.report_html(
        html.Folder(Path("sweep"), "sweep", "sweep", [stats], html.STAT_COLUMNS)
    )
    assert 'class="warnings"' in page and "unsafe past their start" in page


def test_a_sweep_folder_is_read_as_a_sweep_with_the_table_s_own_headers(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps(backend_stats([{**START_BREACH, "seed": 0}])))
    folder = html.read_folder(tmp_path)
    assert folder.kind == "sweep" and folder.columns == html.STAT_COLUMNS
    assert "safe past its start [%]" in html.report_html(folder)


def test_crashed_and_unconverged_runs_and_a_grown_rcm_are_warned_about():
    rows = [
        {**START_BREACH, "seed": 0},
        {"backend": "b", "seed": 1, "error": "Boom"},
        {**START_BREACH, "seed": 2, "convergence_time_s": None, "rcm_max_mm": 6.0},
    ]
    lines = sweep_warnings(backend_stats(rows))
    assert lines[0] == "b: 1 of 3 runs crashed (report.md lists them)"
    assert "b: 66.7 % of runs did not converge" in lines
    assert any(line.startswith("b: the RCM grew in 33.3 % of runs") for line in lines)
    assert lines[-1] == "b UNSAFE: 66.7 % of runs unsafe past their start"
