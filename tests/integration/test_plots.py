"""Figures that rank: grouping of identical behaviours, styles, latency order.

Also exclusions, Pareto, stress.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.transforms import Bbox

from qpbench.experiments import bench_stats
from qpbench.report import axes, compare_figures, stress_report, sweep_report
from qpbench.report import figures as plots
from qpbench.report import performance_figures as performance
from qpbench.report.tables import TABLE_COLUMNS, markdown_table

RESULTS = Path(__file__).resolve().parents[2] / "results"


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


def latency_summary(name, median, ticks=1000, held=0, spread=1.0):
    """A run summary with the solve-time statistics of every solved tick."""
    return {
        "backend": name,
        "ticks": ticks,
        "held_ticks": held,
        "failures": held,
        "solve_us_median": median,
        "solve_us_p95": None if median is None else median * (1 + spread),
        "solve_us_p99": None if median is None else median * (1 + 3 * spread),
        "solve_us_max": None if median is None else median * (1 + 30 * spread),
    }


def row_texts(ax):
    """The texts of a latency figure's rows by their height (data y); not the column's header."""
    return {
        round(t.get_position()[1], 6): t.get_text()
        for t in ax.texts
        if t.get_transform() != ax.transAxes
    }


def test_latency_figure_draws_the_summaries_and_writes_the_tables_medians():
    summaries = [
        latency_summary("slow", 1355.724),
        latency_summary("held", None, held=1000),
        latency_summary("fast", 87.795),
        latency_summary("half", 50.0, held=500),
    ]
    fig = performance.latency_figure(summaries)
    ax = fig.axes[0]
    ticks = sorted(zip(ax.get_yticks(), (t.get_text() for t in ax.get_yticklabels())), reverse=True)
    assert [label for _, label in ticks] == [
        "half (50% of ticks held, left out)",
        "fast",
        "slow",
        "held (all ticks held)",
    ]
    lines = markdown_table(summaries).splitlines()[2:]
    table = {row.split("|")[1].strip(): row.split("|") for row in lines}
    column = [header for _, header, _ in TABLE_COLUMNS].index("solve med [us]") + 1
    written = row_texts(ax)
    for position, (_, label) in zip(sorted(ax.get_yticks(), reverse=True), ticks):
        name = label.split()[0]
        summary = next(s for s in summaries if s["backend"] == name)
        if summary["solve_us_median"] is None:
            assert written[position] == "no measured solve"
            continue
        assert written[position] == table[name][column].strip()  # 1355.7 and 87.8, as the table
        medians = [
            line.get_xdata()[0]
            for line in ax.lines
            if line.get_marker() == "|" and line.get_ydata()[0] == position
        ]
        assert medians == [summary["solve_us_median"]]
    plt.close(fig)


def test_a_share_of_held_ticks_never_reads_100_percent_unless_it_is():
    share = performance.held_share
    assert share(9999, 10000) == "99.99" and share(1, 3) == "33.3"
    assert share(10000, 10000) == "100" and share(915, 1000) == "91.5"
    label = performance.latency_label({**latency_summary("old", 0.0), "held_ticks": 3})
    assert label == "old (no measured solve)"  # a median of 0 us is no measurement


def test_latency_axis_is_log_over_a_decade_else_linear():
    """The axis follows the values drawn: a decade or more, log; less, linear from zero."""
    summaries = [latency_summary("a", 20.0), latency_summary("b", 25.0, spread=0.01)]
    fig = performance.latency_figure(summaries)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log"  # 20 us to 20 * 31 us: more than a decade
    narrow = performance.latency_figure(
        [latency_summary("a", 20.0, spread=0.01), latency_summary("b", 21.0, spread=0.01)]
    )
    assert narrow.axes[0].get_xscale() == "linear" and narrow.axes[0].get_xlim()[0] == 0.0
    plt.close(fig)
    plt.close(narrow)


def crowded_summaries(tip=None):
    """20 backends as a comparison gives them: most on one accuracy, a decade of latencies apart."""
    rng = np.random.default_rng(7)
    names = [
        "daqp-compiled", "daqp-native", "proxsuite-native", "qpsolvers:daqp", "qpsolvers:piqp",
        "vprnn", "lex:daqp-native", "qpsolvers:quadprog", "osqp-native", "vprnn-paper",
        "qpsolvers:proxqp", "lex:proxsuite-native", "clarabel-native", "nullspace", "rnn",
        "rnn-shared", "lex:osqp-native", "lex:clarabel-native", "qpsolvers:osqp",
        "qpsolvers:clarabel",
    ]  # fmt: skip
    latency = np.sort(np.r_[6.9, 29.1, rng.uniform(45, 150, 15), 196.0, 1355.7, 1388.2])
    summaries = []
    for i, (name, x) in enumerate(zip(names, latency)):
        error = tip[i] if tip is not None else (30.0 if i == 9 else 8.8 if i == 15 else 3e-3)
        summaries.append(
            {
                "backend": name,
                "solve_us_median": float(x),
                "tip_rms_mm": float(error),
                "rcm_rms_mm": float(error / 3 if i % 4 else error),
                "held_ticks": 9150 if i == 9 else 0,
            }
        )
    return summaries


def label_boxes_are_apart_and_inside(fig):
    """Every label's renderer extent: no two overlap, each inside its axes and the figure."""
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        boxes = [t.get_window_extent(renderer) for t in ax.texts]
        inside = ax.get_window_extent(renderer).padded(-1.0)  # clear of the spines
        for i, box in enumerate(boxes):
            name = ax.texts[i].get_text()
            assert not any(box.overlaps(other) for other in boxes[i + 1 :]), name
            assert Bbox.union([inside, box]).bounds == inside.bounds, name
            assert Bbox.union([fig.bbox, box]).bounds == fig.bbox.bounds, name


def test_pareto_front_and_a_crowded_figure_whose_labels_do_not_overlap():
    points = [(18.0, 0.003), (21.0, 0.003), (33.0, 0.003), (41.0, 0.0037), (120.0, 8.8)]
    assert performance.pareto_front(points) == [0]
    assert performance.pareto_front([(1, 5), (2, 3), (3, 4), (4, 1)]) == [0, 1, 3]
    summaries = crowded_summaries()
    fig = performance.pareto_figure(summaries)
    for ax in fig.axes:
        assert len(ax.texts) == len(summaries)
        assert {t.get_text() for t in ax.texts} >= {"vprnn-paper (9150 held)", "qpsolvers:clarabel"}
    label_boxes_are_apart_and_inside(fig)
    title = fig.axes[0].title.get_window_extent(fig.canvas.get_renderer())
    assert not any(t.get_window_extent().overlaps(title) for t in fig.axes[0].texts)
    plt.close(fig)


def labels_leave_the_other_points_visible(fig, summaries, radius_pt=3.0):
    """No label of a Pareto axes lies over another backend's marker (``radius_pt``)."""
    renderer = fig.canvas.get_renderer()
    for ax, key in zip(fig.axes, ("tip_rms_mm", "rcm_rms_mm")):
        points = [(s["solve_us_median"], s[key]) for s in summaries]
        centres = ax.transData.transform(np.asarray(points, dtype=float))
        r = radius_pt * fig.dpi / 72.0
        marks = [Bbox.from_extents(x - r, y - r, x + r, y + r) for x, y in centres]
        for i, text in enumerate(ax.texts):
            box = text.get_window_extent(renderer)
            over = [
                summaries[j]["backend"] for j, m in enumerate(marks) if j != i and box.overlaps(m)
            ]
            assert not over, f"{text.get_text()} over {over}"


def test_the_labels_are_placed_alike_every_time():
    summaries = crowded_summaries()
    twin = {k: summaries[2][k] for k in ("solve_us_median", "tip_rms_mm", "rcm_rms_mm")}
    summaries[3].update(twin)  # two labels on one point: adjustText shifts them (seeded)
    placed = []
    for _ in range(2):
        fig = performance.pareto_figure(summaries)
        placed.append([t.get_position() for ax in fig.axes for t in ax.texts])
        plt.close(fig)
    assert placed[0] == placed[1]


def test_a_label_inside_the_axes_on_the_committed_comparison():
    summaries = json.loads((RESULTS / "sinusoid-projected" / "summary.json").read_text())
    fig = performance.pareto_figure(summaries)
    label_boxes_are_apart_and_inside(fig)
    labels_leave_the_other_points_visible(fig, summaries)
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
    rows = bench_stats.read_rows(RESULTS / "bench-sinusoid" / "bench.csv")  # today's statistics
    aggregate = bench_stats.aggregate(rows)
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


# ---------------------------------------------------------------- linear axes, empty panels


def test_an_axis_is_log_only_where_its_values_span_a_decade():
    assert axes.spans_a_decade([1.0, 10.0]) and axes.spans_a_decade([0.0, -1.0, 2e-3, 5e-2])
    assert not axes.spans_a_decade([1.650e-3, 1.654e-3])
    assert not axes.spans_a_decade([1.0, 9.99, np.nan, np.inf])
    assert not axes.spans_a_decade([]) and not axes.spans_a_decade([0.0, 0.0])
    fig, ax = plots.subplots()
    assert not axes.scale_axis(ax, "y", [1.650e-3, 1.654e-3])
    assert ax.get_yscale() == "linear" and ax.get_ylim() == pytest.approx((0.0, 1.1 * 1.654e-3))
    assert axes.scale_axis(ax, "x", [2.0, 40.0]) and ax.get_xscale() == "log"
    plt.close(fig)


def narrow_rows(converged=True):
    """Sweep rows whose errors all lie within 0.2 %."""
    return [
        {
            "backend": "a",
            "seed": seed,
            "error": None,
            "duration_s": 5.0,
            "start_tip_mm": 40.0 + seed,
            "convergence_time_s": 0.5 if converged else None,
            "tip_max_mm": 1.650e-3 * (1 + 1e-3 * seed),
            "rcm_max_mm": 1.652e-3,
            "tip_rms_steady_mm": 1.651e-3 if converged else None,
            "rcm_rms_steady_mm": 1.653e-3 if converged else None,
        }
        for seed in range(3)
    ]


def test_every_log_axis_figure_is_linear_over_a_narrow_range():
    narrow = crowded_summaries(tip=np.linspace(1.650e-3, 1.654e-3, 20))
    fig = performance.pareto_figure(narrow)
    assert fig.axes[0].get_yscale() == "linear" and fig.axes[0].get_ylim()[0] == 0.0
    assert fig.axes[0].get_xscale() == "log"  # 6.9 to 1388 us
    plt.close(fig)
    fig = sweep_report.errors_figure(narrow_rows())
    assert {ax.get_xscale() for ax in fig.axes} == {"linear"}
    assert all(ax.get_xlim()[0] == 0.0 for ax in fig.axes)
    plt.close(fig)
    runs = {"a": series(), "b": series(scale=1.001)}  # errors 1e-3 to 2e-3 mm
    fig = plots.tip_error_figure(runs, plots.make_groups(runs, {}))
    assert fig.axes[0].get_yscale() == "linear" and fig.axes[0].get_ylim()[0] == 0.0
    plt.close(fig)
    wide = {"a": series(), "b": series(scale=100.0)}
    fig = plots.rcm_error_figure(wide, plots.make_groups(wide, {}))
    assert fig.axes[0].get_yscale() == "log"
    plt.close(fig)
    rows = [{"backend": n, "rcm_max_mm": 0.9 + 0.01 * i, "tip_max_mm": 4.0, "held_ticks": 0}
            for i, n in enumerate("abc")]  # fmt: skip
    fig = stress_report.stress_figure({"narrow": rows})
    assert fig.axes[0].get_xscale() == "linear" and fig.axes[1].get_xscale() == "linear"
    plt.close(fig)
    aggregate = [
        bench_row("x", preset, runtime, 1e-9 * (1 + 1e-3 * k), 2e-6)
        for k, (preset, runtime) in enumerate((("low", 10.0), ("mid", 11.0), ("high", 12.0)))
    ]
    fig = performance.bench_pareto_figure(aggregate)
    assert (
        {ax.get_xscale() for ax in fig.axes} == {ax.get_yscale() for ax in fig.axes} == {"linear"}
    )
    plt.close(fig)


def bench_row(backend, preset, runtime, primal, qdot, formulation="projected"):
    """A row of ``bench_stats.aggregate`` for the bench Pareto figure."""
    return {
        "formulation": formulation,
        "backend": backend,
        "preset": preset,
        "mode": "warm",
        "runtime_median_us": runtime,
        "primal_residual_p95": primal,
        "qdot_error_p95": qdot,
    }


def says_why(ax):
    """The text an empty panel writes in its middle (axes coordinates 0.5, 0.5), or None."""
    for text in ax.texts:
        if text.get_transform() == ax.transAxes and text.get_position() == (0.5, 0.5):
            return text.get_text().replace("\n", " ")
    return None


def test_every_empty_panel_says_why():
    fig = sweep_report.errors_figure(narrow_rows(converged=False))
    assert [says_why(ax) for ax in fig.axes[:2]] == [None, None]
    assert all("no run converged" in says_why(ax) for ax in fig.axes[2:])
    plt.close(fig)
    fig = sweep_report.convergence_figure(narrow_rows(converged=False))
    assert "no run converged" in says_why(fig.axes[0])
    plt.close(fig)
    fig = performance.latency_figure([latency_summary("held", None, held=1000)])
    assert "every tick of every run held" in says_why(fig.axes[0])
    plt.close(fig)
    fig = performance.pareto_figure([{"backend": "a", "solve_us_median": None}])
    assert all("no backend to draw" in says_why(ax) for ax in fig.axes)
    plt.close(fig)
    aggregate = [
        bench_row("x", "low", 10.0, 1e-9, 1e-6),
        bench_row("x", "low", None, None, None, formulation="paper"),
        bench_row("x", "mid", 12.0, None, 1e-6, formulation="paper"),
    ]
    fig = performance.bench_pareto_figure(aggregate)
    paper_primal, paper_qdot = fig.axes[0], fig.axes[2]  # columns: paper, projected
    assert "no successful solve" in says_why(paper_primal) and "p95 undefined" in says_why(
        paper_primal
    )
    assert says_why(paper_qdot) is None and "not drawn: x low (no successful solve)" in (
        paper_qdot.get_xlabel().replace("\n", " ")
    )
    plt.close(fig)
    fig = stress_report.stress_figure({"s": [{"backend": "a", "rcm_max_mm": 2.0}]})
    assert says_why(fig.axes[0]) is None and "no value" in says_why(fig.axes[1])
    plt.close(fig)
    blank = {**series(), "mu": np.full(200, np.nan)}
    fig = plots.manipulability_figure({"a": blank}, plots.make_groups({"a": blank}, {}))
    assert "no tick of any run has a manipulability mu" in says_why(fig.axes[0])
    plt.close(fig)
    fig = plots.tip_error_figure(
        {"a": {**blank, "tip_error_mm": np.full(200, np.nan)}},
        plots.make_groups({"a": blank}, {}),
    )
    assert "nothing to draw" in says_why(fig.axes[0])
    plt.close(fig)
