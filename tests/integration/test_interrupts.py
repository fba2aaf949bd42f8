"""Interrupts and reruns lose nothing and mix nothing (issue 14.3), with real processes and signals.

- Ctrl-C (SIGINT to the process group) on ``compare --jobs 2`` stops within
  2 s, keeps every finished run, leaves no partial file, and the same command
  then resumes to the files of an uninterrupted run;
- ``--rerun`` with another configuration never mixes two configurations in a
  summary; a later compare of that configuration redoes the other runs;
- a second process on the same folder is refused with a clear line, and
  killing the first frees the folder.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import json
import os
import shlex
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from qpbench.experiments.runner import TIMING_KEYS

from processes import command, finish, start

BACKENDS = "nullspace,daqp-native,proxsuite-native,rnn-shared,vprnn,clarabel-native,osqp-native"
COMPARE = [
    "compare",
    "sinusoid",
    "--solvers",
    BACKENDS,
    "--plant",
    "kinematic",
    "--duration",
    "4",
    "--no-mu-gain",
    "--jobs",
    "2",
    "--series-every",
    "20",
]
#: Series columns measured by the clock: they differ between any two runs.
TIMED_COLUMNS = ("solve_us", "tick_us", "plant_us")

pytestmark = pytest.mark.slow


def wait_for(condition, timeout: float = 120.0, what: str = "") -> None:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def run_files(out: Path) -> list[Path]:
    return sorted(out.glob("runs/*/*.json"))


def untimed_series(path: Path) -> list[list[str]]:
    """A series file's rows without the clock's columns."""
    text = gzip.decompress(path.read_bytes()).decode()
    rows = [line.split(",") for line in io.StringIO(text).read().splitlines()]
    keep = [i for i, name in enumerate(rows[0]) if not name.startswith(TIMED_COLUMNS)]
    return [[row[i] for i in keep] for row in rows]


def untimed_record(path: Path) -> dict:
    return {k: v for k, v in json.loads(path.read_text()).items() if k not in TIMING_KEYS}


def test_ctrl_c_stops_within_2_s_keeps_finished_runs_and_resumes_to_the_same_files(tmp_path):
    out = tmp_path / "interrupted"
    process = start([*COMPARE, "--out", str(out)], tmp_path)
    wait_for(
        lambda: len(run_files(out)) >= 1 or process.poll() is not None,
        what="the first finished run",
    )
    assert process.poll() is None, process.communicate()
    sent = time.monotonic()
    os.killpg(process.pid, signal.SIGINT)
    process.wait(timeout=30)
    stopped = time.monotonic() - sent
    _, stderr = process.communicate()
    assert stopped < 2.0, f"took {stopped:.2f} s to stop"
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "the same command resumes" in stderr
    kept = run_files(out)
    assert 1 <= len(kept) < len(BACKENDS.split(",")), [p.name for p in kept]
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")], "a partial file was left"
    for path in kept:  # every kept run is whole, with its configuration and its series
        record = json.loads(path.read_text())
        assert record["config"]["duration_s"] == 4.0 and "error" not in record
        assert (out / "series" / path.parent.name / path.name.replace(".json", ".csv.gz")).is_file()
    stamps = {path.name: path.stat().st_mtime_ns for path in kept}

    resumed = finish([*COMPARE, "--out", str(out)], tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert resumed.stderr.count("finished earlier, kept") == len(kept)
    assert {p.name: p.stat().st_mtime_ns for p in kept} == stamps

    reference = tmp_path / "uninterrupted"
    done = finish([*COMPARE, "--out", str(reference)], tmp_path)
    assert done.returncode == 0, done.stderr
    files = {p.relative_to(out) for p in out.rglob("*") if p.is_file()}
    assert files == {p.relative_to(reference) for p in reference.rglob("*") if p.is_file()}
    for name in sorted(files):
        if name.parts[0] == "runs":
            assert untimed_record(out / name) == untimed_record(reference / name), name
        elif name.parts[0] == "series":
            assert untimed_series(out / name) == untimed_series(reference / name), name
        elif name.name == "config.json":
            assert (out / name).read_text() == (reference / name).read_text()
    resumed_summary = [untimed_record_of(s) for s in json.loads((out / "summary.json").read_text())]
    assert resumed_summary == [
        untimed_record_of(s) for s in json.loads((reference / "summary.json").read_text())
    ]


def untimed_record_of(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


def test_rerun_with_another_configuration_never_mixes_two_in_a_summary(tmp_path):
    out = tmp_path / "mixed"
    base = [
        "compare",
        "sinusoid",
        "--solvers",
        "daqp-native,nullspace,proxsuite-native",
        "--plant",
        "kinematic",
        "--no-mu-gain",
        "--jobs",
        "1",
        "--out",
        str(out),
    ]
    first = finish([*base, "--duration", "0.3"], tmp_path)
    assert first.returncode == 0, first.stderr
    rerun = finish([*base[:3], "daqp-native", *base[4:], "--duration", "0.2", "--rerun"], tmp_path)
    assert rerun.returncode == 0, rerun.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [(s["backend"], s["duration_s"]) for s in summary] == [("daqp-native", 0.2)]
    assert (
        "left out of the summary" in rerun.stderr and "nullspace, proxsuite-native" in rerun.stderr
    )
    assert (
        json.loads((out / "runs" / "nullspace" / "0.json").read_text())["config"]["duration_s"]
        == 0.3
    )  # kept, not lost
    again = finish(
        [*base, "--duration", "0.2"], tmp_path
    )  # this configuration: the 0.3 s runs are redone
    assert again.returncode == 0, again.stderr
    assert again.stderr.count("finished earlier") == 1
    summary = json.loads((out / "summary.json").read_text())
    assert [s["duration_s"] for s in summary] == [0.2, 0.2, 0.2]
    assert [s["backend"] for s in summary] == ["daqp-native", "nullspace", "proxsuite-native"]
    for s in summary:
        assert s["ticks"] == 200


def test_a_second_process_on_the_same_folder_is_refused_and_killing_the_first_frees_it(tmp_path):
    out = tmp_path / "shared"
    first = start([*COMPARE, "--out", str(out)], tmp_path)
    try:
        wait_for(
            lambda: (out / "config.json").exists() or first.poll() is not None,
            what="the first compare to start",
        )
        assert first.poll() is None
        began = time.monotonic()
        second = finish([*COMPARE, "--out", str(out)], tmp_path, timeout=60)
        assert time.monotonic() - began < 30
        assert second.returncode == 2 and second.stdout == ""
        lines = second.stderr.strip().splitlines()
        assert (
            len(lines) == 1 and f"in use by another qpbench process (pid {first.pid})" in lines[0]
        ), second.stderr
        report = finish(["report", str(out)], tmp_path, timeout=60)
        assert report.returncode == 2 and "in use by another qpbench process" in report.stderr
        os.kill(
            first.pid, signal.SIGKILL
        )  # the main process only: its workers must not keep the lock
        first.wait(timeout=30)
        third = finish([*COMPARE, "--out", str(out)], tmp_path)
        assert third.returncode == 0, third.stderr
        assert len(json.loads((out / "summary.json").read_text())) == len(BACKENDS.split(","))
    finally:
        try:
            os.killpg(first.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        first.communicate()


def test_sigterm_stops_like_ctrl_c(tmp_path):
    out = tmp_path / "terminated"
    process = start([*COMPARE, "--out", str(out)], tmp_path)
    wait_for(
        lambda: len(run_files(out)) >= 1 or process.poll() is not None,
        what="the first finished run",
    )
    sent = time.monotonic()
    os.killpg(process.pid, signal.SIGTERM)
    process.wait(timeout=30)
    assert time.monotonic() - sent < 2.0
    assert process.returncode == 130, process.communicate()
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert all(np.isfinite(json.loads(p.read_text())["tip_rms_mm"]) for p in run_files(out))


def test_a_background_job_of_a_script_stops_on_ctrl_c_and_resumes(tmp_path):
    """``qpbench compare ... &`` in a non-interactive shell inherits SIGINT ignored (issue 24).

    The CLI restores it: SIGINT to the group stops the compare within 2 s, its
    finished runs kept, and the same command resumes from them.
    """
    assert _ignores_sigint(_background_job("sleep 5")[1]), "bash leaves SIGINT to its jobs"
    out = tmp_path / "background"
    line = " ".join([shlex.quote(word) for word in command([*COMPARE, "--out", str(out)])])
    shell, pid = _background_job(line, tmp_path)
    try:
        wait_for(lambda: len(run_files(out)) >= 1 or shell.poll() is not None, what="a run")
        assert shell.poll() is None, shell.communicate()
        sent = time.monotonic()
        os.killpg(shell.pid, signal.SIGINT)
        wait_for(lambda: not os.path.exists(f"/proc/{pid}") or _zombie(pid), 10, "the job's end")
        stopped = time.monotonic() - sent
    finally:
        with contextlib.suppress(ProcessLookupError):  # whatever is left of the group
            os.killpg(shell.pid, signal.SIGKILL)
        shell.communicate(timeout=30)
    assert stopped < 2.0, f"took {stopped:.2f} s to stop"
    kept = run_files(out)
    assert 1 <= len(kept) < len(BACKENDS.split(","))
    resumed = finish([*COMPARE, "--out", str(out)], tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert resumed.stderr.count("finished earlier, kept") == len(kept)


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def _background_job(line: str, cwd: Path | None = None) -> tuple[subprocess.Popen, int]:
    """``LINE &`` in a non-interactive bash (its own session): the shell and the job's pid."""
    shell = subprocess.Popen(
        ["bash", "-c", f"{line} & echo $!; wait"],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    return shell, int(shell.stdout.readline())


def _ignores_sigint(pid: int) -> bool:
    """Whether ``pid`` comes to ignore SIGINT within 1 s (bash sets it just after the fork)."""
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        with open(f"/proc/{pid}/status") as status:
            ignored = int(next(s for s in status if s.startswith("SigIgn:")).split()[1], 16)
        if ignored & (1 << (signal.SIGINT - 1)):
            return True
        time.sleep(0.01)
    return False
