"""`qpbench stress`: the stress scenarios in each formulation, and the side-by-side report.

See qpbench.experiments.stress.
"""

from __future__ import annotations

import json

import matplotlib.image
from click.testing import CliRunner

from qpbench.report import stress_report as stress
from qpbench.cli import cli
from qpbench.experiments.stress import takers


def test_stress_suite_writes_the_side_by_side_report(tmp_path):
    out = tmp_path / "stress"
    args = [
        "stress",
        "--solvers",
        "daqp-native",
        "--scenarios",
        "fast",
        "--formulations",
        "projected,soft",
        "--duration",
        "0.2",
        "--jobs",
        "1",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "warning: daqp-native UNSAFE" in result.output  # projected holds from t = 0
    table = json.loads((out / "stress.json").read_text())
    assert table["projected"]["fast"]["daqp-native"]["safe"] is False
    assert table["soft"]["fast"]["daqp-native"]["safe"] is True
    text, floors = (out / "stress.md").read_text().split("# Plant or controller")
    projected, soft = text.split("## soft")
    assert "| daqp-native | **" in projected and "UNSAFE** (controller) | 0/1 |" in projected
    assert "| daqp-native | " in soft and "UNSAFE" not in soft and soft.rstrip().endswith("| 1/1 |")
    # projected holds on the kinematic plant too: the controller's fault, not the plant's
    assert "| fast | controller | 0 / 1 of 1 |" in floors.split("## soft")[0]
    floor = json.loads((out / "floor.json").read_text())
    assert floor["projected"]["fast"]["label"] == "controller"
    for formulation in ("projected", "soft"):
        image = matplotlib.image.imread(out / f"stress-{formulation}.png")
        assert image.shape[0] > 100 and image.std() > 0.01  # a drawn figure, not a blank one


def test_cells_name_unsafe_runs_and_missing_ones():
    assert stress.cell(None) == "-"
    assert stress.cell({"error": "boom"}) == "crashed"
    assert stress.cell({"rcm_max_mm": 0.1234, "held_ticks": 0, "safe": True}) == "0.123 / 0"
    assert (
        stress.cell({"rcm_max_mm": 99.8, "held_ticks": 2206, "safe": False})
        == "**99.8 / 2206 UNSAFE**"
    )


def test_an_empty_suite_folder_is_a_clear_error(tmp_path):
    result = CliRunner().invoke(cli, ["stress", "--scenarios", "nope"], catch_exceptions=False)
    assert (
        result.exit_code == 2
        and "nope" in result.output
        and len(result.output.strip().splitlines()) == 1
    )


def test_the_vfi_folders_leave_out_the_backends_that_refuse_it(tmp_path):
    """``stress.takers``: nullspace and the cascades refuse vfi, so its folder runs the others."""
    backends = ["daqp-native", "nullspace", "lex:daqp-native", "daqp-hqp", "vprnn", "rnn"]
    assert takers(backends, "vfi") == ["daqp-native", "rnn"]
    assert takers(backends, "soft") == ["daqp-native", "lex:daqp-native", "daqp-hqp", "rnn"]
    assert takers(backends, "projected") == backends
    out = tmp_path / "stress"
    args = ["stress", "--solvers", "daqp-native,nullspace", "--scenarios", "fast"]
    args += ["--formulations", "vfi", "--duration", "0.1", "--jobs", "1", "--no-floor"]
    result = CliRunner().invoke(cli, [*args, "--out", str(out)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    table = json.loads((out / "stress.json").read_text())
    assert list(table["vfi"]["fast"]) == ["daqp-native"]
    assert table["vfi"]["fast"]["daqp-native"]["safe"] is True
