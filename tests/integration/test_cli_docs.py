"""docs/cli.md and the commands agree (issue 24.7).

On the formulations each command's ``--formulation`` accepts, and on the
folders ``qpbench report`` takes; what lies outside is one line naming it.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from qpbench.cli import cli
from qpbench.model.catalog import FORMULATIONS

DOCS = (Path(__file__).resolve().parents[2] / "docs" / "cli.md").read_text()


def section(command: str) -> str:
    """The text of ``## `qpbench COMMAND ...`` in docs/cli.md, up to the next section."""
    match = re.search(rf"^## `qpbench {command}\b.*?(?=^## |\Z)", DOCS, re.M | re.S)
    assert match, f"docs/cli.md has no section for qpbench {command}"
    return match.group(0)


def documented_formulations(command: str) -> set[str]:
    """The formulations the docs name where they describe ``command``'s --formulation.

    Its table row or paragraph; "as for `run`" stands for run's row.
    """
    units = re.split(r"\n(?=\|)|\n\n", section(command))
    words: set[str] = set()
    for unit in (u for u in units if "--formulation" in u):
        if "as for `run`" in unit:
            return documented_formulations("run")
        words |= set(re.findall(r"\w+", unit))
    return words & set(FORMULATIONS)


COMMANDS = sorted(
    name
    for name, command in cli.commands.items()
    if any(p.name == "formulation" for p in command.params)
)


@pytest.mark.parametrize("name", COMMANDS)
def test_the_docs_name_exactly_the_formulations_a_command_accepts(name):
    option = next(p for p in cli.commands[name].params if p.name == "formulation")
    assert documented_formulations(name) == set(option.type.choices), name  # type: ignore[attr-defined]


def test_export_controller_refuses_paper_in_one_line(tmp_path):
    result = CliRunner().invoke(
        cli,
        ["export-controller", "sinusoid", "--formulation", "paper", "--out", str(tmp_path / "c")],
    )
    assert result.exit_code == 2 and "formulation 'paper'" in result.output, result.output
    assert not (tmp_path / "c").exists()


def test_report_names_what_it_takes_for_anything_else(tmp_path):
    documented = section("report")
    for kind, marker in (
        ("compare", "runs/"),
        ("bench", "aggregate.json"),
        ("sweep", "sweep.csv"),
        ("stress suite", "stress.json"),
    ):
        assert f"| {kind} | `{marker.rstrip('/')}" in documented, kind
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("x")
    for target, what in (
        ("empty", "holds no finished runs"),
        ("file", "a file"),
        ("none", "no such"),
    ):
        old = os.getcwd()
        os.chdir(tmp_path)
        try:
            result = CliRunner().invoke(cli, ["report", target])
        finally:
            os.chdir(old)
        assert result.exit_code == 2 and len(result.output.splitlines()) == 1, result.output
        assert (
            what in result.output
            and "qpbench report takes a compare (runs/), bench" in result.output
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "file"]


def test_backend_options_have_their_precise_names_too():
    """``--solver/--solvers`` take backend names; ``--backend/--backends`` name them (issue 22)."""
    for name, command in cli.commands.items():
        for param in command.params:
            if param.name in ("solver", "solvers") and name != "export-controller":
                plain = param.name.replace("solver", "backend")
                assert f"--{plain}" in param.opts, (name, param.opts)
    result = CliRunner().invoke(
        cli, ["run", "sinusoid", "--backend", "daqp-native", "--duration", "0.01"]
    )
    assert result.exit_code == 0 and "daqp-native" in result.output, result.output
