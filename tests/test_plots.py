"""Figures that rank: grouping of identical behaviours, styles, latency order.

Also exclusions, Pareto, stress.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from qpbench.report import compare_figures, stress_report
from qpbench.report import figures as plots
from qpbench.report import performance_figures as performance

RESULTS = Path(__file__).resolve().parents[1] / "results"


def series(n=200, scale=1.0, solve=None, status=None):
    """A synthetic run of ``n`` ticks whose errors and joint angles are scaled by ``scale``."""
    t = np.arange(n) * 1e-3
    wave = np.sin(2 * np.pi * t)
    return {
        "t": t,
        "tip": np.column_stack([0.5 + 0.01 * wave, 0.1 + 0.01 * wave, np.full(n, 0.23)]),
        "X_d": np.column_stack([0.5 + 0.01 * wave, 0.1 + 0.01 * wave, np.full(n, 0.23)]),
        "tip_error_mm": scale * (1e-3 + 1e-3 * wave**2),
        "rcm_error_mm": scale * (1e-3 + 5e-4 * wave**2),
        "mu": 0.3 + 0.01 * wave,
        "q": np.outer(wave, np.linspace(0.1, 0.7, 7)) * scale,
        "solve_us": np.full(n, 20.0) if solve is None else np.asarray(solve, dtype=float),
        "status": np.zeros(n) if status is None else np.asarray(status),
    }


def test_identical_runs_are_one_group_and_different_ones_are_not():
    a = series()
    runs = {
        "a": a,
        "a_copy": {
            **a,
            "tip_error_mm": a["tip_error_mm"] * (1 + 1e-9),
        },  # equal to plotting precision
        "worse": series(scale=3.0),
        "a_again": {k: np.copy(v) for k, v in a.items()},
    }
    assert plots.behaviour_groups(runs) == [["a", "a_copy", "a_again"], ["worse"]]


def test_grouping_threshold_is_the_plotting_precision_of_the_axis():
    a = series()
    b = {
        **a,
        "tip_error_mm": 5 * a["tip_error_mm"],
    }  # a: 1e-3..2e-3 mm, b: 5e-3..1e-2 mm, one decade in all
    span = 1.0  # decades
    for shift, together in ((0.9, True), (1.1, False)):  # in units of precision x span
        c = {**a, "tip_error_mm": a["tip_error_mm"] * 10 ** (shift * plots.PLOT_PRECISION * span)}
        groups = plots.behaviour_groups({"a": a, "b": b, "c": c})
        assert (["a", "c"] in groups) is together, (shift, groups)


def test_a_single_visible_difference_splits_a_group():
    a = series()
    q = a["q"].copy()
    q[100, 3] += 0.05 * np.ptp(q[:, 3])  # 5 % of joint 4's range at one tick
    nan_mu = a["mu"].copy()
    nan_mu[5] = np.nan  # a tick without an instance
    runs = {"a": a, "q": {**a, "q": q}, "nan": {**a, "mu": nan_mu}, "short": series(n=100)}
    assert plots.behaviour_groups(runs) == [["a"], ["q"], ["nan"], ["short"]]


def test_group_labels_name_the_size_the_kind_and_every_member():
    members = ["daqp-native", "osqp-native", "nullspace"]
    assert plots.group_label(["vprnn"]) == "vprnn"
    label = plots.group_label(members[:2], {"daqp-native": True, "osqp-native": True})
    assert label.startswith("2 QP solvers, one curve:") and "daqp-native, osqp-native" in label
    label = plots.group_label(
        members, {"daqp-native": True, "osqp-native": True, "nullspace": False}
    )
    assert label.startswith("3 backends, one curve (2 QP solvers, nullspace):")
    assert plots.group_label(members, {}).startswith("3 backends, one curve:")
    assert all(name in label.replace("\n", " ") for name in members)


def test_line_styles_are_all_different_and_neighbours_differ_in_both():
    styles = [plots.line_style(i) for i in range(20)]
    assert len({(s["color"], s["ls"]) for s in styles}) == 20
    assert len({s["color"] for s in styles[:10]}) == 10
    for s, t in zip(styles, styles[1:]):
        assert s["color"] != t["color"] and s["ls"] != t["ls"]


def test_time_figures_draw_each_group_once_with_its_label():
    a = series()
    runs = {"a": a, "b": {k: np.copy(v) for k, v in a.items()}, "c": series(scale=5.0)}
    groups = plots.make_groups(runs, {"a": True, "b": True, "c": False})
    fig = plots.tip_error_figure(runs, groups)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert len(fig.axes[0].lines) == 2 and labels[0].startswith("2 QP solvers") and labels[1] == "c"
    plt.close(fig)
    fig = plots.trajectory_figure(runs, groups)
    top = fig.axes[0]
    desired = [line for line in top.lines if line.get_label() == "desired"][0]
    assert desired.get_zorder() > max(
        line.get_zorder() for line in top.lines if line is not desired
    )
    assert fig.legends[0].get_texts()[0].get_text() == "desired"
    plt.close(fig)


def test_measured_solve_times_leave_out_held_failed_and_missing_ticks():
    solve = [10.0, 20.0, np.nan, 0.0, 30.0, 40.0]
    status = [0, 1, 2, 2, 2, 0]
    values, left_out = performance.measured_solve_times(series(n=6, solve=solve, status=status))
    assert values.tolist() == [10.0, 20.0, 40.0] and left_out == 3


def test_latency_is_sorted_by_median_with_all_held_backends_last_and_not_drawn():
    n = 100
    runs = {
        "slow": series(n, solve=np.full(n, 900.0)),
        "held": series(n, solve=np.zeros(n), status=np.full(n, 2)),
        "fast": series(n, solve=np.linspace(10, 30, n)),
        "half": series(
            n,
            solve=np.r_[np.full(50, 50.0), np.zeros(50)],
            status=np.r_[np.zeros(50), np.full(50, 2)],
        ),
    }
    assert [row[0] for row in performance.latency_rows(runs)] == ["fast", "half", "slow", "held"]
    fig = performance.latency_figure(runs)
    ax = fig.axes[0]
    ticks = sorted(zip(ax.get_yticks(), (t.get_text() for t in ax.get_yticklabels())), reverse=True)
    assert [label for _, label in ticks] == [
        "fast",
        "half (50% of ticks held, left out)",
        "slow",
        "held (all ticks held)",
    ]
    low, high = ax.get_xlim()
    assert 5.0 < low < 10.0 and 900.0 < high < 1e4  # only measured solve times, no 1e-3 box
    plt.close(fig)


def test_pareto_front_and_labels_that_do_not_overlap():
    points = [
        (18.0, 0.003),
        (21.0, 0.003),
        (33.0, 0.003),
        (41.0, 0.0037),
        (66.0, 0.003),
        (66.7, 0.003),
        (120.0, 8.8),
    ]
    assert performance.pareto_front(points) == [0]
    assert performance.pareto_front([(1, 5), (2, 3), (3, 4), (4, 1)]) == [0, 1, 3]
    summaries = [
        {
            "backend": f"backend-{i}",
            "tip_rms_mm": y,
            "rcm_rms_mm": y,
            "solve_us_median": x,
            "failures": 9 if i == 3 else 0,
        }
        for i, (x, y) in enumerate(points)
    ]
    fig = performance.pareto_figure(summaries)
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        boxes = [t.get_window_extent(renderer) for t in ax.texts]
        assert len(boxes) == len(points)
        assert not any(b.overlaps(c) for i, b in enumerate(boxes) for c in boxes[i + 1 :])
    assert any("backend-3 (9 held)" == t.get_text() for t in fig.axes[0].texts)
    plt.close(fig)


def test_stress_figure_has_one_row_per_scenario_on_todays_folders(tmp_path):
    folders = [RESULTS / "sinusoid-projected", RESULTS / "sinusoid-paper"]
    path = stress_report.write_stress_figure(tmp_path / "stress.png", folders)
    assert path.stat().st_size > 10_000
    scenarios = dict(stress_report.read_summaries(f) for f in folders)
    fig = stress_report.stress_figure(scenarios)
    assert len(fig.axes) == 6
    held = fig.axes[5]  # sinusoid (paper): held ticks
    red = [line for line in held.lines if line.get_color() == "#d62728"]
    paper = json.loads((folders[1] / "summary.json").read_text())
    assert len(red) == sum(1 for s in paper if s["failures"])
    plt.close(fig)


def test_bench_pareto_has_every_backend_and_formulation():
    aggregate = json.loads((RESULTS / "bench-sinusoid" / "aggregate.json").read_text())
    fig = performance.bench_pareto_figure(aggregate)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {r["backend"] for r in aggregate} <= set(labels)
    assert {ax.get_title() for ax in fig.axes} == {
        f"{f}, warm" for f in ("condensed", "paper", "projected")
    }
    plt.close(fig)


@pytest.mark.parametrize("name", list(compare_figures.FIGURES))
def test_every_figure_renders_from_synthetic_runs(name, tmp_path):
    runs = {"a": series(), "b": series(scale=2.0)}
    fig = compare_figures.FIGURES[name](runs, plots.make_groups(runs, {}))
    plots.save(fig, tmp_path / name)
    assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
