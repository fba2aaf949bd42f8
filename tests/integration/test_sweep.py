"""Sweeps on dask.distributed.

Equal to serial runs bit for bit, resumable, robust to killed workers, bad input.
"""

from __future__ import annotations

import csv
import functools
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from processes import start

import qpbench
from qpbench.model import initial
from qpbench.cli import cli
from qpbench.experiments import executors, runner
from qpbench.experiments.folders import load_records, record_path
from qpbench.experiments.sweep import TASK_ONLY_KEYS, TIMING_KEYS
from qpbench.report.sweep_report import FIGURES

BACKENDS = ("daqp-native", "nullspace")


def read_rows(out: Path) -> list[dict]:
    """The records of a sweep folder (one per run), by backend then seed."""
    return sorted(
        ({"error": None, **r} for r in load_records(out)),
        key=lambda row: (row["backend"], row["seed"]),
    )


PROBLEM, SEEDS, DURATION = "random_start", 3, 0.2


def comparable(row: dict) -> dict:
    """A row without its wall-clock timings and where it ran."""
    return {k: v for k, v in row.items() if k not in TIMING_KEYS and k not in TASK_ONLY_KEYS}


def serial_row(problem: str, backend: str, seed: int, duration: float) -> dict:
    """The row of (backend, seed) done as a user would, one ``qpbench.run`` by name."""
    summary = qpbench.run(problem, backend, duration=duration, seed=seed).summary
    return comparable(
        {
            **initial.start_offsets(qpbench.load_problem(problem, seed=seed)),
            **summary,
            "error": None,
        }
    )


def serial_rows(problem: str, backends, seeds, duration: float) -> dict[tuple[str, int], dict]:
    return {(b, s): serial_row(problem, b, s, duration) for b in backends for s in seeds}


def csv_rows(out: Path) -> list[dict]:
    """``sweep.csv`` without its timing columns."""
    with open(out / "sweep.csv", newline="") as handle:
        return [
            {k: v for k, v in row.items() if k not in TIMING_KEYS} for row in csv.DictReader(handle)
        ]


def as_cells(row: dict) -> dict:
    """A row as ``sweep.csv`` writes it (null as an empty cell, numbers by ``str``)."""
    return {k: "" if v is None else str(v) for k, v in row.items()}


@pytest.fixture(scope="module")
def serial():
    return serial_rows(PROBLEM, BACKENDS, range(SEEDS), DURATION)


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    return qpbench.sweep(PROBLEM, BACKENDS, SEEDS, out, workers=2, duration=DURATION)


def test_local_cluster_sweep_equals_serial_runs_bit_for_bit(local_sweep, serial):
    rows = read_rows(local_sweep.out)
    assert local_sweep.ran == len(serial) and local_sweep.kept == 0
    assert {(r["backend"], r["seed"]) for r in rows} == set(serial)
    for row in rows:
        assert comparable(row) == serial[row["backend"], row["seed"]], (row["backend"], row["seed"])
    assert len({row["worker"] for row in rows}) == 2  # both workers took tasks
    expected = [as_cells(serial[r["backend"], r["seed"]]) for r in rows]
    assert [
        {k: v for k, v in row.items() if k in serial[(BACKENDS[0], 0)]}
        for row in csv_rows(local_sweep.out)
    ] == expected


def test_sweep_writes_the_report_and_the_figures(local_sweep):
    out = local_sweep.out
    for name in (
        "config.json",
        "sweep.csv",
        "report.md",
        "summary.json",
        "report.html",
        "environment.json",
        *FIGURES,
    ):
        assert (out / name).is_file(), name
    report = (out / "report.md").read_text()
    for backend in BACKENDS:
        assert f"| {backend} | {SEEDS} |" in report
    assert (
        f"qpbench run {PROBLEM} --solver nullspace --seed 2 --duration 0.2 --plant dynamic"
        in report
    )
    header = (out / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == [
        "problem",
        "backend",
        "formulation",
        "plant",
        "duration_s",
        "seed",
        "ticks",
    ]
    assert set(initial.START_KEYS) <= set(header) and "worker" not in header


def test_the_reported_command_repeats_the_seed(local_sweep, tmp_path):
    line = next(
        line
        for line in (local_sweep.out / "report.md").read_text().splitlines()
        if "--seed 1 " in line
    )
    args = line.strip().strip("`").split()[1:]
    result = CliRunner().invoke(cli, [*args, "--json", str(tmp_path / "run.json")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "run.json").read_text())
    row = json.loads(record_path(local_sweep.out, summary["backend"], 1).read_text())
    shared = summary.keys() & row.keys()  # run --json adds its preset and settings
    assert {k: v for k, v in comparable(summary).items() if k in shared} == {
        k: v for k, v in comparable(row).items() if k in shared
    }


def test_resume_runs_only_what_is_missing(local_sweep, serial, tmp_path):
    out = tmp_path / "resumed"
    first = qpbench.sweep(PROBLEM, BACKENDS[:1], 2, out, workers=1, duration=DURATION, report=False)
    kept = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (out / "runs").rglob("*.json")}
    again = qpbench.sweep(PROBLEM, BACKENDS, SEEDS, out, workers=1, duration=DURATION)
    assert (first.ran, again.kept, again.ran) == (2, 2, len(serial) - 2)
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in kept} == kept  # nothing done twice
    assert csv_rows(out) == csv_rows(local_sweep.out)
    nothing = qpbench.sweep(PROBLEM, BACKENDS, SEEDS, out, duration=DURATION, report=False)
    assert (nothing.ran, nothing.kept) == (0, len(serial))


def test_a_worker_loads_the_scenario_once_for_all_its_tasks(tmp_path, serial):
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        outcome = qpbench.sweep(
            PROBLEM,
            BACKENDS,
            SEEDS,
            tmp_path / "out",
            scheduler=cluster.scheduler_address,
            duration=DURATION,
            report=False,
        )
        (info,) = client.run(lambda: runner.nominal_problem.cache_info()._asdict()).values()
    assert (info["misses"], info["hits"]) == (1, len(serial) - 1)
    assert {(r["backend"], r["seed"]): comparable(r) for r in outcome.rows} == serial


def invoke(*args):
    return CliRunner().invoke(cli, ["sweep", *args])


@pytest.mark.parametrize(("args", "message"), [
    (["--seeds", "0", "--solvers", "daqp-native"], "seeds must be at least 1"),
    (["--seeds", "3", "--solvers", "daqp-native,no-such"], "unknown backend 'no-such'"),
    (["--seeds", "3", "--solvers", "daqp-native", "--scheduler", "tcp://127.0.0.1:9"],
     "cannot reach the Dask scheduler"),
    (["--seeds", "3", "--solvers", "daqp-native", "--workers", "0"],
     "workers must be at least 1"),
    (["--seeds", "3", "--solvers", "daqp-native", "--workers", "2", "--scheduler", "tcp://127.0.0.1:9"],
     "not both"),
    (["--seeds", "3", "--solvers", "daqp-native", "--duration", "0.0001"],
     "at least one control period"),
])  # fmt: skip
def test_bad_input_is_one_line_exit_2_and_no_work(args, message, tmp_path, monkeypatch):
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1)
    out = tmp_path / "never"
    result = invoke(PROBLEM, *args, "--out", str(out))
    assert result.exit_code == 2, result.output
    assert result.output.strip().splitlines() == [result.output.strip()]
    assert result.output.startswith("qpbench: error:") and message in result.output, result.output
    assert not out.exists()


def test_a_folder_of_another_configuration_is_refused(local_sweep):
    before = sorted(p.name for p in local_sweep.out.iterdir())
    result = invoke(
        PROBLEM,
        "--seeds",
        "3",
        "--solvers",
        "nullspace",
        "--duration",
        "0.3",
        "--out",
        str(local_sweep.out),
    )
    assert (
        result.exit_code == 2
        and "another configuration (duration_s: 0.2 there, 0.3 now)" in result.output
    )
    other = invoke(
        "sinusoid_random", "--seeds", "3", "--solvers", "nullspace", "--out", str(local_sweep.out)
    )
    assert other.exit_code == 2 and "another configuration (problem" in other.output
    assert sorted(p.name for p in local_sweep.out.iterdir()) == before


def test_a_crashing_run_is_a_row_and_the_sweep_goes_on(tmp_path):
    # With 0.7105 rad of margin, seed 0 of random_start finds no pose in its draws (its best margin
    # is 0.7095 rad): its run raises; seed 2's best is 0.7119 rad: it runs.
    source = Path(qpbench.load_nominal("random_start").source)
    problem = tmp_path / "tight.toml"
    problem.write_text(source.read_text().replace("limit_margin = 0.05 ", "limit_margin = 0.7105 "))
    outcome = qpbench.sweep(
        problem, ["daqp-native"], [2, 0], tmp_path / "out", workers=1, duration=DURATION
    )
    errors = {row["seed"]: row["error"] for row in outcome.rows}
    assert outcome.ran == 2 and errors[2] is None, errors
    assert "random_pose (seed 0): no configuration 0.7105 rad inside the joint limits" in errors[0]
    assert "| daqp-native | 2 | 1 |" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.slow
def test_a_worker_killed_mid_task_has_its_task_rerun_elsewhere(tmp_path):
    from distributed import Client, LocalCluster

    seeds, duration = 4, 3.0
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        killed: dict = {}

        def kill_a_busy_worker():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                busy = {w: keys for w, keys in client.processing().items() if keys}
                if busy and (tmp_path / "out" / "config.json").exists():
                    worker = sorted(busy)[0]
                    pid = client.run(os.getpid, workers=[worker])[worker]
                    killed.update(address=worker, keys=set(client.processing()[worker]))
                    os.kill(pid, signal.SIGKILL)
                time.sleep(0.02)

        killer = threading.Thread(target=kill_a_busy_worker)
        killer.start()
        outcome = qpbench.sweep(
            "sinusoid_random",
            ["daqp-native"],
            seeds,
            tmp_path / "out",
            scheduler=cluster.scheduler_address,
            duration=duration,
            report=False,
        )
        killer.join()
    assert killed and outcome.ran == seeds
    rows = {row["seed"]: row for row in read_rows(tmp_path / "out")}
    run = functools.partial(runner.execute, _setup(duration))
    rerun = [
        seed
        for seed in rows
        if executors.dask_key(run, runner.Task("daqp-native", seed)) in killed["keys"]
    ]
    assert rerun, killed
    for seed in rerun:
        assert rows[seed]["worker"] != killed["address"] and rows[seed]["error"] is None
    serial = serial_rows("sinusoid_random", ["daqp-native"], range(seeds), duration)
    assert {seed: comparable(row) for seed, row in rows.items()} == {
        s: serial["daqp-native", s] for s in range(seeds)
    }


def _setup(duration: float) -> runner.Setup:
    return runner.make_setup("sinusoid_random", None, "dynamic", duration, 0)


def _start_cli(out: Path, *args: str) -> subprocess.Popen:
    command = ["sweep", PROBLEM, "--seeds", "4", "--solvers", ",".join(BACKENDS)]
    command += ["--duration", "1.0", "--workers", "2", "--out", str(out), *args]
    return start(command, out.parent)


def _wait_for_tasks(process: subprocess.Popen, out: Path, count: int) -> None:
    deadline = time.monotonic() + 180
    while len(list((out / "runs").glob("*/*.json"))) < count:
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.05)


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_the_same_csv(tmp_path):
    out = tmp_path / "killed"
    process = _start_cli(out)
    _wait_for_tasks(process, out, 2)
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C: the whole foreground group
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130 and "run the same command to continue" in " ".join(
        stderr.split()
    ), stderr
    interrupted = {p: p.read_bytes() for p in (out / "runs").rglob("*.json")}
    assert 2 <= len(interrupted) < 8 and len(csv_rows(out)) == len(interrupted)
    process = _start_cli(out)
    _wait_for_tasks(process, out, len(interrupted) + 1)
    os.killpg(
        process.pid, signal.SIGKILL
    )  # the client and its local cluster, with no chance to clean up
    process.wait(timeout=30)
    survived = {p: p.read_bytes() for p in (out / "runs").rglob("*.json")}
    process = _start_cli(out)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    assert f"{len(survived)} runs finished earlier, kept" in " ".join(stderr.split())
    assert {
        p: p.read_bytes() for p in survived
    } == survived and interrupted.items() <= survived.items()
    serial = serial_rows(PROBLEM, BACKENDS, range(4), 1.0)
    expected = [as_cells(serial[b, s]) for b in sorted(BACKENDS) for s in range(4)]
    assert [{k: v for k, v in row.items() if k in expected[0]} for row in csv_rows(out)] == expected


def test_rcm_grew_compares_the_excursion_with_the_start():
    from qpbench.report.sweep_stats import backend_stats, rcm_grew

    base = {
        "backend": "b",
        "seed": 0,
        "start_rcm_mm": 5.0,
        "rcm_safety_mm": 1.0,
        "convergence_time_s": 1.0,
    }
    assert not rcm_grew({**base, "rcm_max_mm": 5.4})  # 0.5 mm, whatever rcm_safety_mm
    assert rcm_grew({**base, "rcm_max_mm": 5.6})
    assert not rcm_grew({**base, "rcm_max_mm": 60.0, "error": "crashed"})
    rows = [
        {**base, "seed": k, "rcm_max_mm": value} for k, value in enumerate((5.0, 7.0, 30.0, 5.5))
    ]
    assert backend_stats(rows)[0]["rcm_grew_pct"] == 50.0
