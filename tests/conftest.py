"""Shared fixtures (problems are built once per test session), and each test's mark by folder.

``tests/unit/``: no subprocess, no closed loop longer than 0.2 s (``pytest
tests/unit``, about a minute); ``tests/integration/``: the rest (the CLI as a
process, closed loops, experiments, reports). Each test is marked ``unit`` or
``integration`` by its folder, so ``-m unit`` selects the same tests too.
Helpers shared by both folders live in ``tests/`` (``states.py``,
``processes.py``, ``data/``).
"""

from __future__ import annotations

import numpy as np
import pytest

import qpbench


@pytest.fixture(scope="session")
def sinusoid():
    """The default scenario in its default (projected) formulation."""
    return qpbench.load_problem("sinusoid")


@pytest.fixture(scope="session")
def problems_by_formulation():
    """The sinusoid scenario in each formulation."""
    return {f: qpbench.load_problem("sinusoid", formulation=f) for f in qpbench.FORMULATIONS}


@pytest.fixture(scope="session")
def random_configurations(sinusoid):
    """60 seeded joint configurations inside 90% of the joint limits."""
    rng = np.random.default_rng(1234)
    return rng.uniform(0.9 * sinusoid.q_min, 0.9 * sinusoid.q_max, size=(60, 7))


def pytest_collection_modifyitems(config, items):
    """Mark every test ``unit`` or ``integration`` by the folder it is in."""
    for item in items:
        folder = item.path.parent.name
        if folder in ("unit", "integration"):
            item.add_marker(getattr(pytest.mark, folder))
