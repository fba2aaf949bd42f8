"""Every dotted ``qpbench.…`` name the docs and the README cite exists (docs current with code).

A name moved or renamed in the code and not in the docs fails here, with its file and line.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = re.compile(r"`(qpbench(?:\.[A-Za-z_][A-Za-z0-9_]*)+)")


def resolves(dotted: str) -> bool:
    """Whether ``dotted`` is a module, or a module's attribute path."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def references() -> list[tuple[str, str]]:
    found = []
    for path in [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md"]:
        for number, line in enumerate(path.read_text().splitlines(), 1):
            found += [(f"{path.name}:{number}", ref) for ref in REFERENCE.findall(line)]
    return found


def test_the_rule_can_fail():
    assert resolves("qpbench.model.rows.equal_norm_rows")
    assert not resolves("qpbench.model.qp.equal_norm_rows")
    assert not resolves("qpbench.no_such_module")


@pytest.mark.parametrize("where, name", references())
def test_every_name_the_docs_cite_exists(where, name):
    assert resolves(name), f"{where}: {name} is not in the code"
