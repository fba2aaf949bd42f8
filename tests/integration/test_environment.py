"""The machine's record (environment.json), the results' checksum, the settings in report.html."""

from __future__ import annotations

import json

import pytest

import qpbench
from qpbench.experiments import environment as env
from qpbench.experiments.runner import TIMING_KEYS

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 25
model\t\t: 1
model name\t: AMD EPYC
stepping\t: 1
cpu MHz\t\t: 2445.414
flags\t\t: fpu vme hypervisor avx2

processor\t: 1
model name\t: another
"""


def test_cpu_details_read_the_first_processor():
    fields = env.cpuinfo_fields(CPUINFO)
    assert fields["model name"] == "AMD EPYC"
    details = env.cpu_details(fields)
    assert details == {
        "cpu_id": "cpu family 25, model 1, stepping 1",
        "cpu_mhz": 2445.414,
        "virtualized": True,
    }
    assert env.cpu_details({}) == {"cpu_id": None, "cpu_mhz": None, "virtualized": None}


@pytest.mark.parametrize(
    "files, boost",
    [
        ({"cpufreq/boost": "1\n"}, "on"),
        ({"cpu0/cpufreq/boost": "0\n"}, "off"),
        ({"intel_pstate/no_turbo": "1\n"}, "off"),
        ({"intel_pstate/no_turbo": "0\n"}, "on"),
        ({}, None),
    ],
)
def test_boost_state_where_the_kernel_says(tmp_path, files, boost):
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert env.boost_state(tmp_path) == boost


def test_frequency_governor_or_none(tmp_path):
    assert env.frequency_governor(tmp_path) is None
    (tmp_path / "cpu0" / "cpufreq").mkdir(parents=True)
    (tmp_path / "cpu0" / "cpufreq" / "scaling_governor").write_text("performance\n")
    assert env.frequency_governor(tmp_path) == "performance"


def test_environment_records_load_and_scaling_keys():
    record = env.environment()
    for key in ("cpu", "cpu_id", "frequency_governor", "boost", "load_average", "virtualized"):
        assert key in record
    assert record["load_average"] is None or len(record["load_average"]) == 3


def test_the_checksum_ignores_timings_and_sees_everything_else():
    row = {"backend": "a", "tip_rms_mm": 0.1, "solve_us_median": 10.0, "wall_s": 3.0}
    same = {**row, **{key: 99.0 for key in TIMING_KEYS}, "worker": "tcp://x"}
    assert env.results_checksum([row]) == env.results_checksum([same])
    assert env.results_checksum([row]) != env.results_checksum([{**row, "tip_rms_mm": 0.2}])
    bench = {"backend": "a", "success_rate": 90.0}
    timed = {**bench, "runtime_median_us": 5.0, "runtime_sgm_ratio": 1.2}
    assert env.results_checksum([bench]) == env.results_checksum([timed])


def test_a_compare_folder_records_settings_checksum_and_shows_them(tmp_path):
    out = tmp_path / "c"
    qpbench.compare(
        "sinusoid",
        ["daqp-native"],
        out,
        plant="kinematic",
        duration=0.02,
        mu_gain=False,
        preset="high",
        settings={"options": {"iter_limit": 500}},
    )
    settings = json.loads((out / "settings.json").read_text())
    assert settings["daqp-native"]["preset"] == "high"
    assert settings["daqp-native"]["options"]["iter_limit"] == 500
    assert settings["daqp-native"]["options"]["primal_tol"] == 1e-9  # the preset's
    record = json.loads((out / "environment.json").read_text())
    summaries = json.loads((out / "summary.json").read_text())
    assert record["results_sha256"] == env.results_checksum(summaries)
    assert "effective_settings" not in summaries[0]
    page = (out / "report.html").read_text()
    assert "Backend settings" in page and "options.iter_limit = 500" in page
    assert record["results_sha256"] in page and "frequency governor" in page


def test_a_folder_without_an_environment_record_gets_none(tmp_path):
    env.record_checksum(tmp_path, [{"backend": "a"}], "summary.json")
    assert not (tmp_path / "environment.json").exists()  # the machine of now did not run it


def test_two_identical_compares_have_one_checksum(tmp_path):
    sums = []
    for name in ("a", "b"):
        qpbench.compare(
            "sinusoid",
            ["daqp-native", "nullspace"],
            tmp_path / name,
            plant="kinematic",
            duration=0.05,
            mu_gain=False,
        )
        sums.append(json.loads((tmp_path / name / "environment.json").read_text()))
    assert sums[0]["results_sha256"] == sums[1]["results_sha256"]
