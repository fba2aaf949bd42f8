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


def test_the_default_set_resolves_to_backends_that_take_the_formulation():
    """``--solvers default``: available backends, in the set's order; ``vfi`` refusals left out."""
    from qpbench.backends.registry import registry
    from qpbench.experiments.compare import resolve_backends
    from qpbench.experiments.default_set import DEFAULT_BACKENDS, default_backends

    names, left_out = default_backends("projected")
    assert names == list(DEFAULT_BACKENDS) and left_out == {}
    assert resolve_backends(names) == names and set(names) <= set(registry().names())
    kept, refused = default_backends("vfi")
    assert {"nullspace", "daqp-hqp-compiled"} <= set(refused)
    assert all(registry().factory(n).refusal("vfi") == why for n, why in refused.items())
    assert all("does not solve formulation 'vfi'" in why for why in refused.values())
    assert kept == [n for n in DEFAULT_BACKENDS if n not in refused]
    assert resolve_backends("default") == names  # the set by name, as the library takes it


def _baselines(out, **options):
    outcome = qpbench.compare(
        "sinusoid", ["proxsuite-native", "osqp-native", "vprnn"], out, duration=0.5,
        plant="kinematic", **options,
    )  # fmt: skip
    return {r["backend"]: r for r in outcome.records}, outcome


def test_the_shared_baseline_is_each_exact_qp_backends_own(tmp_path):
    """Mode ``qp``: one h0 = 0 run of daqp-native for the QP backends, equal to each one's own
    (``all``) to 1e-6 relative (docs/performance.md, "The first hour"); vprnn's is on request."""
    seen = []
    shared, outcome = _baselines(tmp_path / "qp", progress=lambda label, *_: seen.append(label))
    own, _ = _baselines(tmp_path / "all", mu_gain="all")
    assert {label for label in seen if "h0 = 0" in label} == {"daqp-native, h0 = 0"}
    assert (
        outcome.config["mu_gain"] == "qp" and outcome.config["mu_baseline_backend"] == "daqp-native"
    )
    for name in ("proxsuite-native", "osqp-native"):
        assert shared[name]["mu_baseline_backend"] == "daqp-native"
        assert own[name]["mu_baseline_backend"] == name
        assert abs(shared[name]["mu_baseline"] / own[name]["mu_baseline"] - 1) < 1e-6
        assert abs(shared[name]["mu_gain_pct"] - own[name]["mu_gain_pct"]) < 1e-4
    assert shared["vprnn"]["mu_baseline_backend"] is None and shared["vprnn"]["mu_gain_pct"] is None
    assert own["vprnn"]["mu_baseline_backend"] == "vprnn" and own["vprnn"]["mu_gain_pct"] > 0
    summary = {s["backend"]: s for s in json.loads((tmp_path / "qp" / "summary.json").read_text())}
    assert summary["osqp-native"]["mu_baseline_backend"] == "daqp-native"


def test_mu_gain_modes_are_configurations_and_a_shared_baseline_is_resumed(tmp_path):
    """A folder of one mode refuses another (naming ``mu_gain``); a resumed ``qp`` compare
    reuses the recorded shared baseline; ``none`` runs none."""
    import pytest

    from qpbench.experiments.folders import baseline_path, read_record

    options = {"duration": 0.2, "plant": "kinematic"}
    qpbench.compare("sinusoid", ["osqp-native"], tmp_path, **options)
    assert baseline_path(tmp_path, "daqp-native").exists()
    with pytest.raises(ValueError, match="mu_gain: 'qp' there, 'all' now"):
        qpbench.compare("sinusoid", ["osqp-native"], tmp_path, mu_gain="all", **options)
    seen = []
    again = qpbench.compare(
        "sinusoid", ["osqp-native", "clarabel-native"], tmp_path,
        progress=lambda label, *_: seen.append(label), **options,
    )  # fmt: skip
    assert again.kept == ["osqp-native"] and set(seen) == {"clarabel-native"}
    record = read_record(tmp_path, "clarabel-native")
    assert record["mu_baseline"] == read_record(tmp_path, "osqp-native")["mu_baseline"]
    none = qpbench.compare(
        "sinusoid", ["osqp-native"], tmp_path / "none", mu_gain="none", **options
    )
    assert none.records[0]["mu_gain_pct"] is None and "mu_baseline_backend" not in none.records[0]
    assert none.config["mu_gain"] == "none" and not (tmp_path / "none" / "baselines").exists()
    with pytest.raises(ValueError, match="--mu-gain: expected one of qp, all, none"):
        qpbench.compare("sinusoid", ["osqp-native"], tmp_path / "bad", mu_gain="some", **options)
