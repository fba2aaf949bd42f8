"""The command line end to end: exit codes, files, JSON keys, bad input, resume, report."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import processes

from qpbench.common import files
from qpbench.experiments import folders, runner
from qpbench.model import initial
from qpbench.cli import cli
from qpbench.experiments.folders import record_path
from qpbench.experiments.runner import Task, longest_first
from qpbench.sim.metrics import METRIC_KEYS
from qpbench.report.compare_figures import FIGURES as TIME_FIGURES, SUMMARY_FIGURES

SHORT = ["--duration", "0.2", "--no-mu-gain", "--jobs", "1"]

FIGURES = (*TIME_FIGURES, *SUMMARY_FIGURES)  # every figure of a compare folder


def invoke(*args):
    result = CliRunner().invoke(cli, list(args), catch_exceptions=False)
    return result


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "sinusoid"
    result = invoke(
        "compare", "sinusoid", "--solvers", "proxsuite-native,nullspace", "--out", str(out), *SHORT
    )
    assert result.exit_code == 0, result.output
    return out, result


def test_console_script_is_installed():
    script = shutil.which(
        "qpbench", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")
    )
    assert script is not None
    done = subprocess.run([script, "--version"], capture_output=True, text=True, check=True)
    assert "qpbench" in done.stdout


def test_list_shows_problems_and_backends():
    result = invoke("list")
    assert result.exit_code == 0
    for name in ("sinusoid", "circle", "osqp", "proxsuite-native", "vprnn", "nullspace"):
        assert name in result.output


def test_show_prints_the_diagnostics():
    result = invoke("show", "sinusoid")
    assert result.exit_code == 0
    assert "paper" in result.output and "condensed" in result.output


def test_run_writes_the_summary_json(tmp_path):
    path = tmp_path / "run.json"
    result = invoke(
        "run",
        "sinusoid",
        "--solver",
        "proxsuite-native",
        "--plant",
        "kinematic",
        "--duration",
        "0.2",
        "--json",
        str(path),
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(path.read_text())
    assert set(METRIC_KEYS) <= set(summary)
    assert summary["backend"] == "proxsuite-native" and summary["failures"] == 0
    assert summary["tip_max_mm"] < 1.0


def test_compare_writes_tables_series_and_plots(compared):
    out, result = compared
    for name in ("summary.csv", "summary.json", "summary.md", "config.json", *FIGURES):
        assert (out / name).is_file(), name
    summaries = json.loads((out / "summary.json").read_text())
    assert [s["backend"] for s in summaries] == ["proxsuite-native", "nullspace"]
    for summary in summaries:
        assert set(METRIC_KEYS) <= set(summary)
        assert folders.series_path(out, summary["backend"]).is_file()
    assert "proxsuite-native" in (out / "summary.md").read_text()
    assert "tip [mm]" in result.output and "RMS/max" in result.output


def test_compare_resumes_without_redoing_finished_runs(compared):
    out, _ = compared
    stamp = record_path(out, "nullspace").stat().st_mtime_ns
    result = invoke(
        "compare", "sinusoid", "--solvers", "proxsuite-native,nullspace", "--out", str(out), *SHORT
    )
    assert result.exit_code == 0
    assert result.output.count("finished earlier") == 2
    assert record_path(out, "nullspace").stat().st_mtime_ns == stamp


def test_compare_rerun_redoes_them(compared):
    out, _ = compared
    stamp = record_path(out, "nullspace").stat().st_mtime_ns
    result = invoke(
        "compare", "sinusoid", "--solvers", "nullspace", "--out", str(out), "--rerun", *SHORT
    )
    assert result.exit_code == 0
    assert record_path(out, "nullspace").stat().st_mtime_ns != stamp


def test_compare_refuses_a_folder_of_another_configuration(compared):
    out, _ = compared
    result = CliRunner().invoke(
        cli,
        [
            "compare",
            "sinusoid",
            "--solvers",
            "nullspace",
            "--out",
            str(out),
            "--duration",
            "0.3",
            "--no-mu-gain",
        ],
    )
    assert result.exit_code == 2
    assert "another configuration" in result.output


def test_report_regenerates_tables_and_plots(compared, tmp_path):
    out, _ = compared
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    for name in ("summary.md", "summary.csv", *FIGURES):
        (copy / name).unlink()
    result = invoke("report", str(copy))
    assert result.exit_code == 0
    for name in ("summary.md", "summary.csv", *FIGURES):
        assert (copy / name).is_file()
    assert (copy / "summary.json").read_text() == (out / "summary.json").read_text()


BAD_ARGUMENTS = [
    (["run", "nope", "--solver", "osqp"], "unknown problem 'nope'"),
    (["run", "sinusoid", "--solver", "magic"], "unknown backend 'magic'"),
    (["compare", "sinusoid", "--solvers", "osqp,magic"], "unknown backend 'magic'"),
    (["compare", "sinusoid", "--solvers", ","], "--solvers is empty"),
    (["run", "sinusoid", "--solver", "osqp", "--plant", "wooden"], "Invalid value for '--plant'"),
    (
        ["run", "sinusoid", "--solver", "osqp", "--formulation", "x"],
        "Invalid value for '--formulation'",
    ),
    (["run", "sinusoid", "--solver", "osqp", "--duration", "-1"], "Invalid value for '--duration'"),
    (["run", "/no/such/file.toml", "--solver", "osqp"], "no such scenario file"),
    (["report", "/no/such/dir"], "/no/such/dir: no such folder; qpbench report takes a compare"),
    (
        ["run", "sinusoid", "--solver", "osqp-native", "--set", "options.max_itr=5"],
        "unknown solver option(s) ['max_itr']",
    ),
    (["bench", "sinusoid", "--solvers", "vprnn"], "not QP backends"),
    (["bench", "sinusoid", "--settings", "ultra"], "--presets: unknown"),
]


@pytest.mark.parametrize("args,message", BAD_ARGUMENTS, ids=[" ".join(a) for a, _ in BAD_ARGUMENTS])
def test_bad_input_is_one_line_and_nonzero(args, message):
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output


def test_malformed_scenario_file_is_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("robot = 3\n")
    result = CliRunner().invoke(cli, ["run", str(path), "--solver", "osqp"])
    assert result.exit_code == 2
    assert str(path) in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1


def crashing_for(name, real, message):
    """``real``, raising ``RuntimeError(message)`` for backend ``name``.

    ``real`` is ``qpbench.run`` or ``harness.baseline_mu_mean``.
    """

    def flaky(problem, backend, **kwargs):
        if getattr(backend, "name", backend) == name:
            raise RuntimeError(message)
        return real(problem, backend, **kwargs)

    return flaky


def test_a_crashing_run_is_recorded_and_the_comparison_goes_on(tmp_path, monkeypatch):
    from qpbench.sim import harness

    real_run = harness.run
    monkeypatch.setattr(harness, "run", crashing_for("nullspace", real_run, "simulated crash"))
    out = tmp_path / "flaky"
    result = invoke(
        "compare", "sinusoid", "--solvers", "nullspace,proxsuite-native", "--out", str(out), *SHORT
    )
    assert result.exit_code == 0
    summaries = {s["backend"]: s for s in json.loads((out / "summary.json").read_text())}
    assert summaries["nullspace"]["error"] == "RuntimeError: simulated crash"
    assert summaries["proxsuite-native"]["failures"] == 0
    assert "run crashed" in result.output
    monkeypatch.setattr(harness, "run", real_run)  # resuming retries the crashed run only
    result = invoke(
        "compare", "sinusoid", "--solvers", "nullspace,proxsuite-native", "--out", str(out), *SHORT
    )
    assert result.output.count("finished earlier") == 1
    assert "error" not in json.loads(record_path(out, "nullspace").read_text())


def test_parallel_compare_gives_the_same_results(compared, tmp_path):
    out, _ = compared
    parallel = tmp_path / "parallel"
    args = ["--duration", "0.2", "--no-mu-gain", "--jobs", "2"]
    result = invoke(
        "compare",
        "sinusoid",
        "--solvers",
        "proxsuite-native,nullspace",
        "--out",
        str(parallel),
        *args,
    )
    assert result.exit_code == 0, result.output
    serial = {s["backend"]: s for s in json.loads((out / "summary.json").read_text())}
    both = json.loads((parallel / "summary.json").read_text())
    assert [s["backend"] for s in both] == ["proxsuite-native", "nullspace"]
    for summary in both:
        for key in ("tip_rms_mm", "rcm_max_mm", "mu_mean", "failures"):
            assert summary[key] == serial[summary["backend"]][key]


def test_series_round_trip_and_decimation(tmp_path):

    series = {
        "t": np.arange(10) * 1e-3,
        "q": np.arange(70.0).reshape(10, 7) / 7,
        "status": np.zeros(10, dtype=np.int8),
    }
    folders.write_series(tmp_path, "qpsolvers:daqp", folders.decimate(series, 3))
    back = folders.read_series(folders.series_path(tmp_path, "qpsolvers:daqp"))
    assert folders.series_path(tmp_path, "qpsolvers:daqp").parent.name == "qpsolvers-daqp"
    np.testing.assert_allclose(back["t"], series["t"][::3])
    np.testing.assert_allclose(back["q"], series["q"][::3], rtol=1e-9)
    assert back["q"].shape == (4, 7)


def _results(out):
    return {s["backend"]: s for s in json.loads((out / "summary.json").read_text())}


def test_mu_gain_baselines_run_as_tasks_of_their_own(tmp_path):
    """With --mu-gain all each baseline is a task of its own; serial, parallel and harness.run
    agree."""
    import qpbench

    names = ["nullspace", "proxsuite-native"]
    args = ["compare", "sinusoid", "--solvers", ",".join(names), "--duration", "0.2"]
    args += ["--mu-gain", "all"]
    for jobs in ("1", "2"):
        result = invoke(*args, "--jobs", jobs, "--out", str(tmp_path / jobs))
        assert result.exit_code == 0, result.output
    serial, parallel = _results(tmp_path / "1"), _results(tmp_path / "2")
    assert list(serial) == list(parallel) == names
    for name in names:
        expected = qpbench.run("sinusoid", name, duration=0.2, mu_baseline=True).summary
        extras = {
            *initial.START_KEYS,
            *runner.TIMING_KEYS,
            "mu_baseline_backend",
            "mu_baseline",
        }  # a record also has the start, the run's time and its baseline
        for summary in (serial[name], parallel[name]):
            assert [k for k in summary if k not in extras] == [
                k for k in expected if k not in extras
            ]
            assert {k: v for k, v in summary.items() if k not in extras} == {
                k: v for k, v in expected.items() if k not in extras
            }
        assert serial[name]["mu_gain_pct"] > 0.0


def test_mu_gain_modes_on_the_command_line(compared, tmp_path):
    """``--no-mu-gain`` is ``--mu-gain none`` (recorded in config.json); a bad or contradictory
    mode is one line and exit 2 before any run; ``--help`` lists the default set."""
    from qpbench.experiments.default_set import DEFAULT_BACKENDS

    out, _ = compared
    assert json.loads((out / "config.json").read_text())["mu_gain"] == "none"
    assert all(s["mu_gain_pct"] is None for s in _results(out).values())
    for args, message in (
        (["--mu-gain", "some"], "'some' is not one of 'qp', 'all', 'none'"),
        (["--no-mu-gain", "--mu-gain", "all"], "--no-mu-gain contradicts --mu-gain all"),
    ):
        result = processes.finish(["compare", "sinusoid", "--out", "x", *args], tmp_path)
        assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
        assert message in result.stderr and not (tmp_path / "x").exists()
    shown = " ".join(invoke("compare", "--help").output.split())
    assert all(name in shown.replace("- ", "-") for name in DEFAULT_BACKENDS)


def test_a_crashing_baseline_is_recorded_and_retried(tmp_path, monkeypatch):
    from qpbench.sim import harness

    real = harness.baseline_mu_mean
    monkeypatch.setattr(
        harness, "baseline_mu_mean", crashing_for("nullspace", real, "baseline crash")
    )
    out = tmp_path / "flaky"
    args = [
        "compare",
        "sinusoid",
        "--solvers",
        "nullspace,proxsuite-native",
        "--duration",
        "0.2",
        "--mu-gain",
        "all",
        "--out",
        str(out),
    ]
    result = invoke(*args, "--jobs", "2")
    assert result.exit_code == 0, result.output
    summaries = _results(out)
    assert summaries["nullspace"]["error"] == "mu baseline: RuntimeError: baseline crash"
    assert (
        summaries["proxsuite-native"]["mu_gain_pct"] > 0.0
        and "error" not in summaries["proxsuite-native"]
    )
    monkeypatch.setattr(harness, "baseline_mu_mean", real)
    stamp = record_path(out, "proxsuite-native").stat().st_mtime_ns
    result = invoke(*args, "--jobs", "1")
    assert (
        result.output.count("finished earlier") == 1
    )  # resume keeps the finished run, retries the crashed one
    assert record_path(out, "proxsuite-native").stat().st_mtime_ns == stamp
    assert _results(out)["nullspace"]["mu_gain_pct"] > 0.0


def test_longest_tasks_go_first(tmp_path):
    """Expected duration: ticks x tick_us_median of the previous run in --out.

    Unknown runs first.
    """

    for name, tick_us in (("fast", 50.0), ("slow", 900.0), ("medium", 120.0)):
        files.write_json(
            record_path(tmp_path, name), {"backend": name, "ticks": 1000, "tick_us_median": tick_us}
        )
    files.write_json(
        record_path(tmp_path, "crashed"), {"backend": "crashed", "error": "boom", "failures": None}
    )
    names = ["fast", "new", "slow", "crashed", "medium"]
    tasks = [Task(name, 0, baseline) for name in names for baseline in (False, True)]
    ordered = [(task.backend, task.baseline) for task in longest_first(tasks, tmp_path)]
    expected = ["new", "crashed", "slow", "medium", "fast"]
    assert ordered == [(name, baseline) for name in expected for baseline in (False, True)]


def test_series_csv_format_and_text_columns(tmp_path):
    """Numbers as ``%.10g`` on every path.

    A text column falls back to the csv module on both ends.
    """

    numeric = {"t": np.array([0.1, np.nan, -0.0]),
               "q": np.array([[1 / 3, 2.0], [np.inf, 5.0], [7.0, 1e-12]]),
               "status": np.array([0, 2, 1], dtype=np.int8)}  # fmt: skip
    expected = "t,q_1,q_2,status\r\n0.1,0.3333333333,2,0\r\nnan,inf,5,2\r\n-0,7,1e-12,1\r\n"
    assert folders.series_to_csv(numeric) == expected
    mixed = {**numeric, "note": np.array(["a", "b,c", "d"], dtype=object)}
    assert folders.series_to_csv(mixed).splitlines()[2] == 'nan,inf,5,2,"b,c"'
    folders.write_series(tmp_path, "mixed", mixed)
    back = folders.read_series(folders.series_path(tmp_path, "mixed"))
    assert list(back["note"]) == ["a", "b,c", "d"] and back["q"].shape == (3, 2)
    np.testing.assert_array_equal(back["t"], numeric["t"])


def test_write_atomic_keeps_the_old_file_when_interrupted(tmp_path, monkeypatch):
    """A result file is replaced whole or not at all, and is an ordinary readable file."""
    import stat

    path = tmp_path / "summary.json"
    files.write_atomic(path, "old")
    assert stat.S_IMODE(path.stat().st_mode) == 0o644

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        files.write_atomic(path, "new")
    assert path.read_text() == "old" and list(tmp_path.iterdir()) == [path]


def test_redoing_one_run_keeps_its_row(compared, tmp_path):
    """``--rerun`` of a single backend into a finished folder keeps the table order."""
    out, _ = compared
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = [s["backend"] for s in json.loads((copy / "summary.json").read_text())]
    result = invoke(
        "compare", "sinusoid", "--solvers", before[-1], "--out", str(copy), "--rerun", *SHORT
    )
    assert result.exit_code == 0, result.output
    assert [s["backend"] for s in json.loads((copy / "summary.json").read_text())] == before


def test_compare_table_is_readable_at_80_columns(compared):
    """Units in the headers, every cell whole, no line beyond 80 columns, worst cases included."""
    from rich.console import Console

    from qpbench.report.terminal import comparison_table

    out, _ = compared
    summaries = json.loads((out / "summary.json").read_text())
    worst = {
        **summaries[0],
        "backend": "qpsolvers:quadprog",
        "tip_rms_mm": 31.3,
        "tip_max_mm": 54.4,
        "rcm_rms_mm": 123.4,
        "rcm_max_mm": 1234.5,
        "mu_gain_pct": -12.34,
        "solve_us_median": 1011.0,
        "solve_us_p99": 39190.0,
        "failures": 9150,
        "accel_violations": 10000,
        "safe": False,  # the longest word of the vocabulary
        "deadline_miss_pct": 100.0,
        "unverified_steps": 12,
    }
    longest = {**worst, "backend": "lex:proxsuite-native"}  # the longest shipped backend name
    crashed = {"backend": "vprnn-paper", "error": "RuntimeError: boom", "failures": None}
    console = Console(width=80, record=True, color_system=None)
    console.print(
        comparison_table(
            [*summaries, worst, longest, crashed], "sinusoid (projected, dynamic plant)"
        )
    )
    text = console.export_text()
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 80 and "…" not in text
    for unit in (
        "tip [mm]",
        "RCM max",
        "solve [µs]",
        "miss",
        "[%]",
        "*: commanded acceleration above",
        "!: steps reported solved",
    ):
        assert unit in text
    for row in (
        "qpsolvers:quadprog   31.3/54.4   1234",
        "1011/39190  100  9150!/UNSAFE*",
        "vprnn-paper",
        "lex:proxsuite-native",
    ):
        assert row.split()[0] in text and all(part in text for part in row.split())


def test_a_failing_backend_is_data_exit_0(tmp_path):
    """vprnn-paper diverges at t ~ 0.85 s and holds the robot.

    Recorded, exit status 0, for run and compare.
    """
    path = tmp_path / "run.json"
    result = invoke(
        "run",
        "sinusoid",
        "--solver",
        "vprnn-paper",
        "--plant",
        "kinematic",
        "--duration",
        "1.0",
        "--json",
        str(path),
    )
    assert result.exit_code == 0, result.output
    assert json.loads(path.read_text())["failures"] > 0
    result = invoke(
        "compare",
        "sinusoid",
        "--solvers",
        "vprnn-paper,daqp-native",
        "--plant",
        "kinematic",
        "--duration",
        "1.0",
        "--no-mu-gain",
        "--jobs",
        "1",
        "--out",
        str(tmp_path / "out"),
    )
    assert result.exit_code == 0, result.output
    summaries = {
        s["backend"]: s for s in json.loads((tmp_path / "out" / "summary.json").read_text())
    }
    assert summaries["vprnn-paper"]["failures"] > 0 and summaries["daqp-native"]["failures"] == 0


def test_an_unsafe_run_is_reported_on_screen_and_exits_0(tmp_path):
    """`projected` on `fast`: (22) infeasible from t = 0, held ticks.

    A red warning per breach; the table says so.
    """
    result = invoke("run", "fast", "--solver", "daqp-native", "--duration", "0.3")
    assert result.exit_code == 0
    assert (
        "warning: daqp-native UNSAFE:" in result.output
        and "ticks held (backend failed) from t = 0.000 s" in result.output
    )
    out = tmp_path / "fast"
    result = invoke(
        "compare",
        "fast",
        "--solvers",
        "daqp-native",
        "--formulation",
        "soft",
        "--duration",
        "0.3",
        "--no-mu-gain",
        "--out",
        str(out),
    )
    assert result.exit_code == 0 and "UNSAFE" not in result.output
    header, _, row = (out / "summary.md").read_text().splitlines()[2:5]
    # the vocabulary's word, not True
    assert header.rstrip(" |").endswith("safe") and row.rstrip(" |").endswith("| safe")


def test_a_lagging_tip_is_warned_on_screen_but_not_unsafe():
    """`soft` on `fast`: the tip lags the target by up to 65 mm, the shaft stays in the trocar:
    warned, still safe."""
    result = invoke(
        "run", "fast", "--formulation", "soft", "--solver", "daqp-native", "--duration", "1"
    )
    assert result.exit_code == 0, result.output
    text = result.output  # warnings are lines of their own, never wrapped (soft_wrap)
    assert (
        "warning: daqp-native: tip error above 5 mm for 0.989 s from t = 0.011 s "
        "(max 65.3 mm): the tip lags, the run is not unsafe for it"
    ) in text
    assert "UNSAFE" not in text and "  verdict     safe\n" in text  # run's summary


def copy_files(source, target, patterns):
    """The files of ``source`` matching ``patterns`` (glob, relative) copied under ``target``."""
    for pattern in patterns:
        for path in source.glob(pattern):
            (target / path.relative_to(source)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, target / path.relative_to(source))
    return target


def test_report_rerenders_bench_sweep_and_stress_folders_from_what_they_store(tmp_path):
    """No run again: a bench from bench.csv (today's statistics), a sweep from sweep.csv, a
    stress suite from its compare folders' summaries."""
    results = Path(__file__).resolve().parents[2] / "results"
    bench = copy_files(results / "bench-sinusoid", tmp_path / "bench", ["*.csv", "*.json"])
    assert invoke("report", str(bench)).exit_code == 0
    aggregate = json.loads((bench / "aggregate.json").read_text())
    assert all("failed" in row for row in aggregate) and (bench / "pareto.png").is_file()
    assert not any(row["runtime_median_us"] == 0.0 for row in aggregate)  # no failure's 0 us
    sweep = copy_files(results / "sweep-random_start-soft", tmp_path / "sweep", ["*.csv", "*.json"])
    assert invoke("report", str(sweep)).exit_code == 0
    assert {"report.md", "report.html", "sweep_errors.png"} <= {p.name for p in sweep.iterdir()}
    assert "daqp-native" in (sweep / "report.md").read_text()
    stress = copy_files(results / "stress", tmp_path / "stress", ["*.json", "*/*.json"])
    result = invoke("report", str(stress))
    assert result.exit_code == 0 and (stress / "stress-projected.png").is_file(), result.output
