"""``qpbench diff``: two result folders side by side, a regression verdict and its exit status."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from qpbench.cli import cli
from qpbench.report.diff import (
    IMPROVED,
    REGRESSED,
    SAME,
    WITHIN,
    Metric,
    Thresholds,
    compare_metric,
    diff,
)
from qpbench.report.diff_folders import block_spread, folder_kind, spread

#: 50 ticks of the paper's form on the kinematic plant: DAQP at preset ``high`` fails on its
#: rank-deficient RCM rows from t = 0.007 s, at ``default`` it does not.
RUN = ["--formulation", "paper", "--solvers", "daqp-native", "--plant", "kinematic"]
RUN += ["--duration", "0.05", "--no-mu-gain", "--jobs", "1"]


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def presets(tmp_path_factory):
    """Compare folders of daqp-native at presets ``default`` and ``high``."""
    root = tmp_path_factory.mktemp("diff")
    for preset in ("default", "high"):
        result = invoke("compare", "sinusoid", *RUN, "--preset", preset, "--out", root / preset)
        assert result.exit_code == 0, result.output
    return root / "default", root / "high"


def test_another_preset_of_one_backend_prints_the_table_and_exits_1(presets, tmp_path):
    old, new = presets
    result = invoke("diff", old, new, "--out", tmp_path)
    assert result.exit_code == 1, result.output
    assert "daqp-native" in result.output and "failures" in result.output
    assert "configuration differs: preset: 'default' -> 'high'" in result.output
    assert "REGRESSED" in result.output
    record = json.loads((tmp_path / "diff.json").read_text())
    assert record["exit_status"] == 1 and record["kind"] == "compare"
    verdicts = {line["key"]: line["verdict"] for line in record["lines"]}
    assert verdicts["failures"] == REGRESSED and verdicts["safe"] == REGRESSED
    assert "| daqp-native | failures | 0 |" in (tmp_path / "diff.md").read_text()
    table = result.output[result.output.index("metric") : result.output.index("REGRESSED:")]
    assert max(len(line) for line in table.splitlines()) <= 80


def test_a_folder_against_itself_exits_0_and_writes_into_new_diff(presets):
    old, _ = presets
    result = invoke("diff", old, old)
    assert result.exit_code == 0, result.output
    assert "no regression" in result.output
    record = json.loads((old / "diff" / "diff.json").read_text())
    assert record["exit_status"] == 0
    assert {line["verdict"] for line in record["lines"]} == {SAME}


def test_a_threshold_is_settable_per_metric(presets, tmp_path):
    old, new = presets
    loose = Thresholds(overrides={"tip_rms_mm": 1e9})
    lines = {line.key: line for line in diff(old, new, loose).lines}
    assert lines["tip_rms_mm"].verdict == WITHIN and lines["tip_max_mm"].verdict == REGRESSED
    result = invoke("diff", old, new, "--out", tmp_path, "--threshold", "no_such_key=1")
    assert result.exit_code == 2 and "no metric 'no_such_key'" in result.output


def test_folders_of_different_kinds_are_refused(presets, tmp_path):
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "sweep.csv").write_text("backend,seed\n")
    result = invoke("diff", presets[0], tmp_path / "sweep", "--out", tmp_path / "out")
    assert result.exit_code == 2 and "diff compares folders of one kind" in result.output
    assert folder_kind(presets[0]) == "compare" and folder_kind(tmp_path / "sweep") == "sweep"


TIME = Metric("solve_us_median", "solve med [us]", "time")
ERROR = Metric("tip_rms_mm", "tip RMS [mm]", "error", floor=1e-3)


def test_a_timing_is_a_ratio_flagged_only_beyond_factor_and_noise():
    assert compare_metric("b", TIME, 100.0, 140.0, 1.5).verdict == WITHIN
    assert compare_metric("b", TIME, 100.0, 160.0, 1.5).verdict == REGRESSED
    assert compare_metric("b", TIME, 100.0, 160.0, 1.5, noise=2.0).verdict == WITHIN
    assert compare_metric("b", TIME, 100.0, 40.0, 1.5, noise=2.0).verdict == IMPROVED
    assert compare_metric("b", TIME, 100.0, 160.0, 1.5).change == "x1.60"


def test_errors_counts_shares_and_flags_by_their_kind():
    assert compare_metric("b", ERROR, 1.0, 1.05, 0.1).verdict == WITHIN
    assert compare_metric("b", ERROR, 1.0, 1.2, 0.1).verdict == REGRESSED
    assert compare_metric("b", ERROR, 1e-4, 5e-4, 0.1).verdict == WITHIN  # below the floor
    count = Metric("failures", "failures", "count")
    assert compare_metric("b", count, 0, 1, 0.1).verdict == REGRESSED
    share = Metric("safe_pct", "safe [%]", "share", higher_better=True)
    assert compare_metric("b", share, 90.0, 89.5, 1.0).verdict == WITHIN
    assert compare_metric("b", share, 90.0, 85.0, 1.0).verdict == REGRESSED
    flag = Metric("safe", "safe", "flag")
    assert compare_metric("b", flag, True, False, 0.0).verdict == REGRESSED
    assert compare_metric("b", flag, False, True, 0.0).verdict == IMPROVED
    converge = Metric("convergence_time_s", "conv.", "error", floor=1e-3, missing=math.inf)
    assert compare_metric("b", converge, 0.4, None, 0.1).verdict == REGRESSED
    assert compare_metric("b", converge, None, 0.4, 0.1).verdict == IMPROVED


def test_the_noise_is_the_spread_of_repeated_measurements():
    assert spread([10.0, 10.0, 10.0]) == 1.0 and spread([1.0, 2.0]) is None
    rng = np.random.default_rng(0)
    steady = rng.uniform(9.0, 11.0, 1000)
    drifting = steady * np.repeat(np.linspace(1.0, 2.0, 10), 100)  # the machine slows down
    assert block_spread(steady, 50) < 1.05
    factors = np.linspace(1.0, 2.0, 10)
    expected = np.percentile(factors, 90) / np.percentile(factors, 10)
    assert block_spread(drifting, 50) == pytest.approx(expected, rel=0.05)
