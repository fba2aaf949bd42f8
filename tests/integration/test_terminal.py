"""What the terminal shows (issue 24): tables that fit 80 columns, progress everywhere.

Every table the CLI prints, with ``COLUMNS=80`` piped and in a real 80-column
pseudo-terminal: no line wider than 80 and no "…" (a cut number or name);
the plain progress lines outside a terminal (a fake clock, not timings);
``run``'s human summary and ``--json``; ``perf --json`` as the README's
recommendation reads it.
"""

from __future__ import annotations

import io
import json

import pytest
from rich.console import Console

from processes import finish, in_terminal
from qpbench.report import perf_json, recommendation
from qpbench.report.fit import Grid, fitted, parts
from qpbench.report.progress import PlainProgress, clock_text, comparison_progress, interval_s
from qpbench.report.run_summary import summary_lines

SHORT = ["--plant", "kinematic", "--duration", "0.2"]
TWO = "daqp-native,qpsolvers:daqp"
NARROW = {"COLUMNS": "80", "QPBENCH_PROGRESS_INTERVAL": "0.2"}


def assert_fits(text: str, width: int = 80) -> None:
    """No line of ``text`` wider than ``width``, no "…" anywhere."""
    lines = text.splitlines()
    assert lines, "no output"
    widest = max(lines, key=len)
    assert len(widest) <= width, widest
    assert "…" not in text, text


# --- the fitting itself -------------------------------------------------------------------------


def _grid(columns: int, cell: str = "1234.5") -> Grid:
    return Grid(
        ["backend", *(f"column number {i} [us]" for i in range(columns))],
        [
            ["lex:proxsuite-native", *([cell] * columns)],
            ["qpsolvers:quadprog", *([cell] * columns)],
        ],
    )


@pytest.mark.parametrize("width", [40, 60, 80])
def test_a_wide_grid_is_split_with_its_key_column_repeated_and_nothing_cut(width):
    grid = _grid(12)
    console = Console(width=width, record=True, color_system=None)
    tables = fitted(grid, width)
    for table in tables:
        console.print(table)
    text = console.export_text()
    assert_fits(text, width)
    assert len(tables) > 1 and text.count("lex:proxsuite-native") == len(tables)
    assert text.count("1234.5") == 2 * 12  # every cell, whole, once
    assert sorted(i for part in parts(grid, width) for i in part[1:]) == list(range(1, 13))


def test_a_narrow_grid_is_one_table():
    assert parts(_grid(3), 80) == [[0, 1, 2, 3]]


# --- progress -----------------------------------------------------------------------------------


class Clock:
    """A clock the test moves."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_plain_progress_prints_at_its_interval_with_an_estimate_and_once_when_done():
    clock, stream = Clock(), io.StringIO()
    bar = PlainProgress(stream=stream, interval=10.0, clock=clock, background=False)
    task = bar.add_task("compare", total=4, unit="runs")
    bar.start()
    clock.now += 5
    bar.update(task, completed=1)
    assert stream.getvalue() == ""  # 5 s: not yet
    clock.now += 5
    bar.update(task, completed=1)
    assert stream.getvalue() == "progress: 1/4 runs, 0:10 elapsed, about 0:30 left (compare)\n"
    clock.now += 10
    bar.tick()
    assert stream.getvalue().splitlines()[-1].startswith("progress: 1/4 runs, 0:20 elapsed")
    clock.now += 20
    bar.update(task, completed=4, description="last")
    assert stream.getvalue().splitlines()[-1] == "progress: 4/4 runs, 0:40 elapsed, done (last)"
    clock.now += 100
    bar.tick()
    bar.stop()
    assert len(stream.getvalue().splitlines()) == 3  # done once: no line after it


def test_plain_progress_of_an_interrupted_command_prints_its_last_state_at_stop():
    clock, stream = Clock(), io.StringIO()
    with PlainProgress(stream=stream, interval=10.0, clock=clock, background=False) as bar:
        task = bar.add_task("run", total=1.0)
        clock.now += 3
        bar.update(task, completed=0.25)
    assert stream.getvalue() == "progress: 25 %, 0:03 elapsed, about 0:09 left (run)\n"


def test_comparison_progress_counts_runs_on_plain_lines():
    clock, stream = Clock(), io.StringIO()
    bar = PlainProgress(stream=stream, interval=1.0, clock=clock, background=False)
    update = comparison_progress(bar, parallel=False)
    update("a", 0.5, 0, 2)  # run a half done
    clock.now += 2
    update("a", 1.0, 1, 2)
    assert stream.getvalue() == "progress: 1/2 runs, 0:02 elapsed, about 0:02 left (a done)\n"
    update("b", 1.0, 2, 2)
    assert stream.getvalue().splitlines()[-1] == "progress: 2/2 runs, 0:02 elapsed, done (b done)"


def test_the_interval_comes_from_the_environment_else_10_s():
    assert interval_s({}) == 10.0
    assert interval_s({"QPBENCH_PROGRESS_INTERVAL": "0.5"}) == 0.5
    for bad in ("x", "-1", "0", "inf"):
        assert interval_s({"QPBENCH_PROGRESS_INTERVAL": bad}) == 10.0
    assert clock_text(3725) == "1:02:05" and clock_text(65) == "1:05"


# --- every command at 80 columns ------------------------------------------------------------------


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("terminal")


@pytest.fixture(scope="module")
def compared(work):
    """A short compare at COLUMNS=80, and a second one for diff."""
    first = finish(
        ["compare", "sinusoid", "--solvers", TWO, *SHORT, "--out", "c1"], work, env=NARROW
    )
    second = finish(
        ["compare", "sinusoid", "--solvers", TWO, "--plant", "kinematic", "--duration", "0.3",
         "--out", "c2", "--no-mu-gain"], work, env=NARROW,
    )  # fmt: skip
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    return first


COMMANDS = {
    "show": ["show", "sinusoid"],
    "list": ["list"],
    "perf": ["perf", "sinusoid", "--solvers", TWO, "--ticks", "20"],
    "sweep": ["sweep", "sinusoid", "--seeds", "2", "--solvers", TWO, *SHORT, "--workers", "1",
              "--out", "s"],
    "bench": ["bench", "sinusoid", "--instances", "3", "--solvers", TWO, "--presets", "default",
              "--repeats", "1", "--out", "b"],
    "stress": ["stress", "--solvers", "daqp-native", "--scenarios", "fast", "--formulations",
               "projected", "--plant", "kinematic", "--duration", "0.2", "--out", "st"],
    "run": ["run", "sinusoid", "--solver", "daqp-native", *SHORT],
    "diff": ["diff", "c1", "c2", "--all"],
}  # fmt: skip
#: The commands that report progress (plain lines on stderr here).
LONG = ("perf", "sweep", "bench", "stress")


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_table_fits_80_columns_piped(name, work, compared):
    done = finish(COMMANDS[name], work, env=NARROW)
    assert done.returncode in (0, 1), done.stderr  # diff: 1 where a metric regressed
    assert_fits(done.stdout)
    assert "…" not in done.stderr and "Traceback" not in done.stderr
    if name in LONG:
        assert "progress: " in done.stderr and " elapsed" in done.stderr, done.stderr


def test_compare_fits_80_columns_and_reports_progress_on_plain_lines(compared):
    assert_fits(compared.stdout)
    lines = [line for line in compared.stderr.splitlines() if line.startswith("progress: ")]
    # two runs and one h0 = 0 run of daqp-native that both exact QP backends share (--mu-gain qp)
    assert lines and lines[-1].startswith("progress: 3/3 runs,") and "done" in lines[-1]


@pytest.mark.parametrize("name", ["show", "list", "perf", "run"])
def test_tables_fit_a_real_80_column_terminal(name, work):
    done = in_terminal(COMMANDS[name], work, columns=80)
    assert done.returncode == 0, done.stderr
    assert_fits(done.stdout)


def test_compare_fits_a_real_80_column_terminal(work, compared):
    done = in_terminal(["report", "c1"], work, columns=80)  # compare's table, from its folder
    assert done.returncode == 0, done.stderr
    assert_fits(done.stdout)
    assert "daqp-native" in done.stdout and "qpsolvers:daqp" in done.stdout


def test_piped_output_honours_the_terminal_and_columns(work):
    piped = in_terminal(["show", "sinusoid"], work, columns=60, piped=True)
    assert piped.returncode == 0 and "vfi" in piped.stdout
    assert_fits(piped.stdout, 60)
    narrow = finish(["show", "sinusoid"], work, env={"COLUMNS": "50"})
    assert_fits(narrow.stdout, 50)
    assert "(continued)" in narrow.stdout and "hierarchy" in narrow.stdout


# --- run and perf ---------------------------------------------------------------------------------


def test_run_prints_a_summary_with_units_and_json_on_request(work):
    done = finish(COMMANDS["run"], work, env=NARROW)
    assert done.returncode == 0, done.stderr
    for words in ("tip error   RMS", " mm, max ", "RCM error   max", "solve time  median", " µs",
                  "failures    0 ticks", "verdict     safe", "every key: --json"):  # fmt: skip
        assert words in done.stdout, done.stdout
    alone = finish([*COMMANDS["run"], "--json"], work)
    assert alone.returncode == 0, alone.stderr
    assert json.loads(alone.stdout)["backend"] == "daqp-native"
    written = finish([*COMMANDS["run"], "--json", "r.json"], work)
    assert written.returncode == 0 and "r.json (every key)" in written.stdout
    assert json.loads((work / "r.json").read_text())["ticks"] == 200


def test_the_summary_lines_of_a_crashed_run():
    lines = summary_lines({"problem": "p", "backend": "b", "error": "RuntimeError: boom"})
    assert lines[-1] == "  crashed: RuntimeError: boom"


def test_perf_json_is_what_the_recommendation_reads(work):
    done = finish([*COMMANDS["perf"], "--json", "results/perf-sinusoid.json"], work)
    assert done.returncode == 0, done.stderr
    path = work / "results" / "perf-sinusoid.json"
    tables = perf_json.read_tables(path)
    assert [t["formulation"] for t in tables] == ["projected"] and tables[0]["cpu"]
    row = recommendation.perf_record(tables, "daqp-native", "projected")
    assert (
        row is not None
        and row["tick_median_us"] > 0
        and row["tick_p99_us"] >= row["tick_median_us"]
    )
    assert row["cpu"] == tables[0]["cpu"]
    assert recommendation.perf_record(tables, "daqp-native", "paper") is None
