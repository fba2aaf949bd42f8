"""The comparison engine as a library: qpbench.compare returns the records the CLI writes."""

from __future__ import annotations

import json

import qpbench
from qpbench.experiments.folders import record_path
from qpbench.experiments.runner import TIMING_KEYS
from qpbench.report.folder import render


def test_compare_returns_the_records_it_writes_and_resumes(tmp_path):
    names = ["daqp-native", "nullspace"]
    seen = []
    outcome = qpbench.compare(
        "sinusoid",
        names,
        tmp_path,
        duration=0.1,
        mu_gain=False,
        plant="kinematic",
        progress=lambda label, fraction, done, total: seen.append((label, done, total)),
    )
    assert outcome.ran == names and outcome.kept == []
    assert sorted(r["backend"] for r in outcome.records) == sorted(names)
    for record in outcome.records:
        assert json.loads(record_path(tmp_path, record["backend"]).read_text()) == record
    assert {label for label, _, _ in seen} == set(names) and all(total == 2 for _, _, total in seen)
    again = qpbench.compare(
        "sinusoid", names, tmp_path, duration=0.1, mu_gain=False, plant="kinematic"
    )
    assert again.kept == names and again.records == []
    rendered = render(tmp_path)
    assert [s["backend"] for s in rendered.summaries] == names and "sinusoid" in rendered.title
    assert rendered.left_out == []
    assert (tmp_path / "summary.md").exists() and (tmp_path / "fig5_tip_error.png").exists()


def test_compare_in_worker_processes_gives_the_same_summaries(tmp_path):
    names = ["daqp-native", "proxsuite-native"]
    kwargs = {"duration": 0.1, "mu_gain": True, "plant": "kinematic"}
    serial = qpbench.compare("sinusoid", names, tmp_path / "serial", jobs=1, **kwargs)
    pooled = qpbench.compare("sinusoid", names, tmp_path / "pooled", jobs=2, **kwargs)

    def strip(records):
        return {r["backend"]: {k: v for k, v in r.items() if k not in TIMING_KEYS} for r in records}

    assert strip(serial.records) == strip(pooled.records)


def test_a_worker_process_that_dies_is_a_crash_of_its_run_and_is_replaced(tmp_path, monkeypatch):
    """A backend killing its process is recorded; the other runs go on.

    A solver's segfault, say.
    """
    import os

    from qpbench.sim import harness

    real = harness.run

    def dying(problem, backend, **kwargs):
        if backend.name == "nullspace":
            os._exit(3)
        return real(problem, backend, **kwargs)

    monkeypatch.setattr(
        harness, "run", dying
    )  # the workers are forked from this process: they see it
    names = ["nullspace", "daqp-native", "proxsuite-native"]
    outcome = qpbench.compare(
        "sinusoid", names, tmp_path, duration=0.1, mu_gain=False, plant="kinematic", jobs=2
    )
    records = {r["backend"]: r for r in outcome.records}
    assert records["nullspace"]["error"] == "worker process died (exit code 3)"
    assert records["daqp-native"]["failures"] == 0 and records["proxsuite-native"]["failures"] == 0
    assert [s["backend"] for s in outcome.summaries] == names
