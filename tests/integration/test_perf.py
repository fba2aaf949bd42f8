"""``qpbench perf``: the naive path is problem (22) too, and the breakdown measures what it says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

import qpbench
from qpbench.experiments import perf
from qpbench.cli import cli


@pytest.mark.parametrize("formulation", ["paper", "projected"])
def test_naive_path_builds_the_same_qp(problems_by_formulation, formulation):
    """The numpy assembly of :func:`perf.naive_qp` equals the compiled instance, field by field."""
    problem = problems_by_formulation[formulation]
    rng = np.random.default_rng(7)
    for q in problem.q0 + rng.uniform(-0.2, 0.2, size=(5, 7)):
        t = float(rng.uniform(0, problem.duration))
        inst = problem.instance(q, t)
        for name, value in zip(("P", "q", "A", "b", "lb", "ub"), perf.naive_qp(problem, q, t)):
            np.testing.assert_allclose(
                value, getattr(inst, name), rtol=1e-12, atol=1e-12, err_msg=name
            )


def test_model_evaluator_is_the_kinematics(sinusoid):
    """The ``model`` column times the compiled kinematics: the same values as the SX function."""
    model = perf.model_evaluator(sinusoid)
    q = sinusoid.q0 + 0.05
    flat, expected = model(q, sinusoid.rcm), sinusoid.kinematics(q, sinusoid.rcm)
    for name, (start, stop, _) in model.spans.items():
        np.testing.assert_allclose(
            flat[start:stop], np.ravel(expected[name], order="F"), atol=1e-12, err_msg=name
        )


def test_breakdown_rows(sinusoid):
    """Every piece is timed for a backend; the naive rows leave the plant out.

    Ratios use the fastest naive tick.
    """
    rows, plant = perf.run_perf(sinusoid, ["daqp-native", "vprnn-paper"], ticks=20)
    by_name = {row["backend"]: row for row in rows}
    native = by_name["daqp-native"]
    for piece in perf.PIECES:
        assert (
            math.isfinite(native[f"{piece}_median_us"])
            and native[f"{piece}_p99_us"] >= native[f"{piece}_median_us"]
        )
    assert native["failed_pct"] == 0 and native["tick_median_us"] >= native["solve_median_us"]
    assert (
        native["internal_median_us"] <= native["solve_median_us"]
    )  # DAQP's own clock inside our timer
    assert math.isnan(
        by_name["vprnn-paper"]["internal_median_us"]
    )  # a network reports no internal time
    naive = [row for row in rows if row["backend"].startswith("naive ")]
    assert {row["backend"] for row in naive} >= {"naive daqp", "naive osqp"}
    assert all(math.isnan(row["plant_median_us"]) for row in naive)
    assert min(row["naive_ratio"] for row in naive) == pytest.approx(1.0)
    assert plant["plant_p99_us"] >= plant["plant_median_us"] > 0


def test_cli_perf_prints_the_table_with_a_naive_path_where_there_is_one():
    runner = CliRunner(env={"COLUMNS": "250"})  # the table is wide: 7 pieces, median and p99
    result = runner.invoke(cli, ["perf", "sinusoid", "--solvers", "daqp-native", "--ticks", "10"])
    assert result.exit_code == 0, result.output
    assert (
        "daqp-native" in result.output
        and "naive daqp" in result.output
        and "harness" in result.output
    )
    args = ["perf", "sinusoid", "--formulation", "condensed", "--solvers", "daqp-native"]
    result = runner.invoke(cli, [*args, "--ticks", "10"])  # (22) with psi is the naive path's
    assert result.exit_code == 0, result.output
    assert "no naive path for condensed" in result.output and "naive daqp" not in result.output
    result = runner.invoke(
        cli, ["perf", "sinusoid", "--solvers", "no-such-backend", "--ticks", "10"]
    )
    assert result.exit_code == 2 and "no-such-backend" in result.output


def test_perf_backends_are_registered():
    assert {"daqp-native", "proxsuite-native", "osqp-native", "clarabel-native"} <= set(
        qpbench.registry().names()
    )
