"""The instance benchmark: test set, metrics against qpsolvers, export round trip, report."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import qpsolvers

import qpbench
from qpbench.experiments import bench, bench_export, bench_stats
from qpbench.experiments.test_set import build_test_set, collect_states
from qpbench.report import bench_report
from qpbench.backends.presets import solver_options

QPSOLVERS_NAMES = {
    "qpsolvers:osqp": "osqp",
    "qpsolvers:proxqp": "proxqp",
    "qpsolvers:clarabel": "clarabel",
    "qpsolvers:daqp": "daqp",
}
PRESETS = ("default", "mid", "high")


@pytest.fixture(scope="module")
def small_benchmark(tmp_path_factory):
    problem = qpbench.load_problem("sinusoid")
    states = collect_states(problem, 20, seed=3, duration=1.0)
    test_set = build_test_set(problem, states, qpbench.FORMULATIONS_OF_22)
    backends = {
        name: qpbench.registry().available[name] for name in (*QPSOLVERS_NAMES, "proxsuite-native")
    }
    rows = bench.run_benchmark(test_set, backends, PRESETS, repeats=2)
    out = tmp_path_factory.mktemp("bench")
    bench_report.write_outputs(
        out, rows, test_set, {"problem": problem.name, "seed": 3, "repeats": 2}
    )
    return problem, states, test_set, rows, out


def test_states_cover_every_kind(small_benchmark):
    problem, states, test_set, _, _ = small_benchmark
    tags = [s.tag for s in states]
    assert {t: tags.count(t) for t in set(tags)} == {
        "loop": 14,
        "off_trocar": 2,
        "near_singular": 2,
        "bound_active": 2,
    }
    by_tag = {
        t: [i for i in test_set if i.state.tag == t and i.instance.formulation == "condensed"]
        for t in set(tags)
    }
    loop_mu = min(i.instance.mu for i in by_tag["loop"])
    assert all(i.instance.mu < loop_mu for i in by_tag["near_singular"])
    for item in by_tag["bound_active"]:
        x, inst = item.reference, item.instance
        assert x is not None and min(np.min(x - inst.lb), np.min(inst.ub - x)) < 1e-7
    for item in by_tag["off_trocar"]:
        assert 1.0 <= item.diagnostics["rcm_error_mm"] <= 5.0 + 1e-9


def test_paper_instances_off_the_trocar_have_no_reference(small_benchmark):
    _, _, test_set, _, _ = small_benchmark
    off = [i for i in test_set if i.instance.formulation == "paper" and i.state.tag == "off_trocar"]
    assert off and all(not i.diagnostics["consistent"] and i.reference is None for i in off)


def test_metrics_equal_qpsolvers_own(small_benchmark):
    """Residuals of the qpsolvers-backed rows are what qpsolvers' Solution computes.

    For the same call.

    Where the solver reports no success, qpsolvers defines no residual (inf);
    the benchmark still measures the returned x, and such a row is a success
    only if its residuals really are below the accuracy.
    """
    _, _, test_set, rows, _ = small_benchmark
    by_name = {i.name: i for i in test_set}
    checked = 0
    for row in rows:
        if row["backend"] not in QPSOLVERS_NAMES or not row["found"] or row["mode"] != "cold":
            continue
        solver = QPSOLVERS_NAMES[row["backend"]]
        solution = qpsolvers.solve_problem(
            by_name[row["instance"]].as_qpsolvers(),
            solver=solver,
            **solver_options(solver, row["preset"]),
        )
        if not solution.found:  # qpsolvers leaves the residuals undefined (inf)
            continue
        for key, value in (
            ("primal_residual", solution.primal_residual()),
            ("dual_residual", solution.dual_residual()),
            ("duality_gap", solution.duality_gap()),
        ):
            assert row[key] == pytest.approx(value, rel=1e-6, abs=1e-15), (
                row["instance"],
                row["backend"],
                key,
            )
        checked += 1
        if checked >= 40:
            break
    assert checked >= 40


def test_success_follows_the_qpbenchmark_rule(small_benchmark):
    """Found and every residual strictly below the tolerance.

    Found: the solver's own success, qpsolvers' Solution.found.
    """
    _, _, test_set, rows, _ = small_benchmark
    by_name = {i.name: i for i in test_set}
    for row in rows:
        below = all(
            row[k] is not None and row[k] < row["accuracy"]
            for k in ("primal_residual", "dual_residual", "duality_gap")
        )
        assert row["success"] == (row["found"] and below)
    for row in rows[:: max(1, len(rows) // 60)]:
        if row["backend"] in QPSOLVERS_NAMES and row["mode"] == "cold":
            solver = QPSOLVERS_NAMES[row["backend"]]
            solution = qpsolvers.solve_problem(
                by_name[row["instance"]].as_qpsolvers(),
                solver=solver,
                **solver_options(solver, row["preset"]),
            )
            assert row["found"] == bool(solution.found), row
    assert bench.succeeded(True, [1e-6, 0.0, 0.0], 1e-6) is False  # strictly below, as qpbenchmark


def test_cost_and_qdot_errors_against_the_reference(small_benchmark):
    _, _, test_set, rows, _ = small_benchmark
    by_name = {i.name: i for i in test_set}
    for row in rows:
        item = by_name[row["instance"]]
        if row["success"] and row["preset"] == "mid" and item.reference is not None:
            assert row["qdot_error"] < 1e-2
            assert row["cost_error"] > -1e-4  # nobody beats the reference by more than its accuracy


def test_export_and_import_round_trip(small_benchmark):
    _, _, test_set, _, out = small_benchmark
    loaded = bench_export.load_test_set(out / "instances")
    assert len(loaded) == len(test_set)
    for item in test_set[::7]:
        problem = loaded[item.name]
        direct = qpsolvers.Problem.load(str(out / "instances" / f"{item.name}.npz"))
        for name in ("P", "q", "A", "b", "lb", "ub"):
            np.testing.assert_array_equal(getattr(problem, name), getattr(item.instance, name))
            np.testing.assert_array_equal(getattr(direct, name), getattr(item.instance, name))
    diagnostics = (out / "instances" / "diagnostics.csv").read_text().splitlines()
    assert (
        diagnostics[0].startswith("instance,tag,formulation,mu")
        and len(diagnostics) == len(test_set) + 1
    )


def test_report_success_rates_match_the_csv(small_benchmark):
    _, _, _, _, out = small_benchmark
    rows = bench_stats.read_rows(out / "bench.csv")
    report = (out / "report.md").read_text()
    section = None
    seen = 0
    for line in report.splitlines():
        header = re.match(r"## (\w+), (\w+)", line)
        if header:
            section = header.groups()
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        if section and len(cells) == 12 and cells[0] not in ("backend", "---"):
            group = [
                r
                for r in rows
                if (r["formulation"], r["mode"]) == section
                and r["backend"] == cells[0]
                and r["preset"] == cells[1]
            ]
            assert float(cells[2]) == pytest.approx(
                100 * np.mean([r["success"] for r in group]), abs=0.05
            )
            with_reference = [r["success"] for r in group if r["has_reference"]]
            assert cells[3] == (f"{100 * np.mean(with_reference):.1f}" if with_reference else "-")
            solved = [r["runtime_us"] for r in group if r["success"]]  # failures left out, counted
            assert int(cells[5]) == len(group) - len(solved)
            assert cells[6] == (f"{np.median(solved):.1f}" if solved else "-")
            seen += 1
    assert seen == 3 * 2 * 5 * len(PRESETS)  # formulations x modes x backends x settings


def test_shifted_geometric_mean_is_qpbenchmarks():
    from qpbenchmark.shgeom import shgeom

    values = np.array([1.0, 100.0, 2e-5, 0.0])
    assert bench_stats.shifted_geometric_mean(values) == pytest.approx(
        shgeom(values, 10.0), rel=1e-12
    )
    assert bench_stats.shifted_geometric_mean(np.array([1.0, 100.0]), shift=10) == pytest.approx(
        np.sqrt(11 * 110) - 10
    )
    rows = [
        {"backend": "a", "runtime_us": 20.0, "found": True},
        {"backend": "a", "runtime_us": 30.0, "found": False},
        {"backend": "b", "runtime_us": 10.0, "found": True},
        {"backend": "b", "runtime_us": 10.0, "found": True},
    ]
    ratios = bench_stats.sgm_ratios(
        rows
    )  # a failure counts as the 10 s time limit; normalized by the best backend
    best = shgeom(np.array([10e-6, 10e-6]), 10.0)
    assert ratios == {
        "a": pytest.approx(shgeom(np.array([20e-6, bench_stats.TIME_LIMIT_S]), 10.0) / best),
        "b": 1.0,
    }


def test_runtimes_are_over_successful_solves_and_the_failures_counted_beside():
    """A failed solve is stored with runtime 0: it must not pull the median to 0 (issue 23)."""
    rows = [
        {"formulation": "paper", "backend": "a", "preset": "high", "mode": "warm",
         "runtime_us": 0.0 if k < 8 else 20.0 + k, "found": k >= 8, "success": k >= 8,
         "has_reference": True, "primal_residual": None if k < 8 else 1e-12, "qdot_error": None}
        for k in range(10)
    ] + [
        {"formulation": "paper", "backend": "b", "preset": "high", "mode": "warm",
         "runtime_us": 0.0, "found": False, "success": False, "has_reference": True,
         "primal_residual": None, "qdot_error": None}
        for _ in range(10)
    ]  # fmt: skip
    a, b = bench_stats.aggregate(rows)
    assert (a["failed"], a["runtime_median_us"], a["runtime_p95_us"]) == (
        8,
        pytest.approx(np.median([28.0, 29.0])),
        pytest.approx(np.percentile([28.0, 29.0], 95)),
    )
    assert (b["failed"], b["runtime_median_us"], b["runtime_p95_us"]) == (10, None, None)
    # qpbenchmark's score keeps its convention: a solve without a solution is the time limit.
    charged = [bench_stats.TIME_LIMIT_S] * 8 + [28e-6, 29e-6]
    assert a["runtime_sgm_ratio"] == 1.0 and b["runtime_sgm_ratio"] == pytest.approx(
        bench_stats.shifted_geometric_mean(np.full(10, bench_stats.TIME_LIMIT_S))
        / bench_stats.shifted_geometric_mean(np.array(charged))
    )
    meta = {"problem": "p", "instances": 10, "tags": "loop 10", "seed": 0, "repeats": 1}
    text = bench_report.report_markdown(rows, {**meta, "diagnostics": "-"})
    assert "| a | high | 20.0 | 20.0 | 20.0 | 8 | 28.5 |" in text
    assert "| b | high | 0.0 | 0.0 | 0.0 | 10 | - | - |" in text


QPBENCHMARK_RUN = """
import sys
from qpbenchmark.benchmark import main
sys.argv = [
    "qpbenchmark", sys.argv[1], "--results-path", sys.argv[2], "run", "--author", "qpbench-tests"
]
main()
"""


def test_qpbenchmark_runs_the_export_and_agrees_with_the_report(small_benchmark, tmp_path):
    """qpbenchmark 2.7 itself on the exported test set: its success rates are report.md's.

    Run as a subprocess, offline.
    """
    pytest.importorskip(
        "qpbenchmark", reason="qpbenchmark is an extra: pip install 'qpbench[qpbenchmark]'"
    )
    from qpbenchmark import Results
    from qpbenchmark.benchmark import load_test_set

    _, _, test_set, rows, out = small_benchmark
    module = out / "qpbench_sinusoid.py"
    for written in (module, out / "qpbench_sinusoid_no_reference.py"):
        long = [line for line in written.read_text().splitlines() if len(line) > 100]
        assert all(line.lstrip().startswith("qpbenchmark ") for line in long), long  # the command
    csv_path = tmp_path / "results.csv"
    done = subprocess.run(
        [sys.executable, "-c", QPBENCHMARK_RUN, str(module), str(csv_path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    qpbenchmark_set = load_test_set(str(module))
    assert type(qpbenchmark_set).__name__ == "QpbenchSinusoid"
    names = {p.name for p in qpbenchmark_set}
    assert names == {t.name for t in test_set if t.reference is not None}
    tol = qpbenchmark_set.tolerances
    theirs = Results(str(csv_path), qpbenchmark_set).build_success_rate_df(
        {s: t.primal for s, t in tol.items()},
        {s: t.dual for s, t in tol.items()},
        {s: t.gap for s, t in tol.items()},
    )
    report = (out / "report.md").read_text().split("## qpbenchmark test set")[1].split("\n## ")[0]
    compared = 0
    for line in report.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 5 and cells[0] in theirs.index:
            solver, settings, problems, success = cells[0], cells[1], int(cells[2]), float(cells[3])
            assert problems == len(names)
            assert success == pytest.approx(theirs.loc[solver, settings], abs=0.05), (
                solver,
                settings,
            )
            compared += 1
    assert compared == len(QPSOLVERS_NAMES) * len(PRESETS)
    assert (tmp_path / "qpbench_sinusoid.md").is_file()  # qpbenchmark's own report


def test_every_qp_backend_says_whether_its_solver_found_a_solution(sinusoid):
    """``info["found"]`` on a solved step of every QP backend; bench rows depend on it.

    It is qpbenchmark's found.
    """
    inst = sinusoid.instance(sinusoid.q0, 0.0)
    for name, factory in bench.qp_backends().items():
        backend = factory(preset="mid")
        backend.reset(sinusoid, sinusoid.q0)
        step = backend.step(inst, 1e-3)
        assert step.status is qpbench.Status.SOLVED and step.info.get("found") is True, name


def _row(instance, mode, runtime, status="solved", backend="b", preset="default"):
    return {
        "instance": instance,
        "mode": mode,
        "runtime_us": runtime,
        "status": status,
        "formulation": "projected",
        "backend": backend,
        "preset": preset,
    }


def test_warm_gain_pairs_instances_both_modes_solved_and_skips_the_first_warm():
    rows = [
        _row("i0", "cold", 100.0),
        _row("i1", "cold", 100.0),
        _row("i2", "cold", 90.0),
        _row("i3", "cold", 80.0, status="failed"),
        _row("i0", "warm", 100.0),
        _row("i1", "warm", 25.0),
        _row("i2", "warm", 30.0),
        _row("i3", "warm", 10.0),
    ]
    (gain,) = bench_report.warm_gain(rows)
    assert gain["instances"] == 2  # i0 is the warm sequence's reset, i3 failed cold
    assert gain["ratio_median"] == pytest.approx(np.median([100 / 25, 90 / 30]))
    assert gain["cold_median_us"] == 95.0 and gain["warm_median_us"] == 27.5
    assert "| b | default | 2 | 95.0 | 27.5 | 3.50 |" in bench_report.warm_gain_markdown([gain])


def test_the_report_says_what_warm_starting_gains(small_benchmark):
    out = small_benchmark[-1]
    assert "## What warm starting gains" in (out / "report.md").read_text()
    assert (out / "warm_gain.json").exists()
