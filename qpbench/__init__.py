"""qpbench: benchmark of solvers for the hierarchical QP (22) of a surgical robot.

Implements the controller of Hu et al., "Hierarchical optimization control
of redundant manipulator for robot-assisted minimally invasive surgery"
(tool-tip tracking, RCM at the trocar, manipulability) on a KUKA LWR4+.

The package is layered (``docs/architecture.md``): :mod:`qpbench.common` <
:mod:`qpbench.model` < :mod:`qpbench.backends` < ``qpbench.solvers`` <
:mod:`qpbench.sim` < :mod:`qpbench.experiments` < :mod:`qpbench.report` <
:mod:`qpbench.api` < :mod:`qpbench.cli`.  The names below are its public API; each is imported on
first use, so that ``import qpbench`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public name -> the module that defines it.
_PUBLIC = {
    "Backend": "qpbench.backends.base",
    "Status": "qpbench.backends.base",
    "StepResult": "qpbench.backends.base",
    "backend": "qpbench.backends.registry",
    "registry": "qpbench.backends.registry",
    "Controller": "qpbench.backends.controller",
    "controller": "qpbench.backends.controller",
    "Instance": "qpbench.model.instance",
    "Problem": "qpbench.model.problem",
    "SingularConfiguration": "qpbench.model.instance",
    "list_problems": "qpbench.model.catalog",
    "load_nominal": "qpbench.model.loading",
    "load_problem": "qpbench.model.loading",
    "FORMULATIONS": "qpbench.model.catalog",
    "FORMULATIONS_OF_22": "qpbench.model.catalog",
    "ScenarioError": "qpbench.model.scenario",
    "RunResult": "qpbench.sim.harness",
    "run": "qpbench.sim.harness",
    "Comparison": "qpbench.experiments.compare",
    "compare": "qpbench.api",
    "sweep": "qpbench.api",
    "stress": "qpbench.api",
    "render": "qpbench.report.folder",
}

__all__ = [
    "Backend",
    "Comparison",
    "Controller",
    "FORMULATIONS",
    "FORMULATIONS_OF_22",
    "Instance",
    "Problem",
    "RunResult",
    "ScenarioError",
    "SingularConfiguration",
    "Status",
    "StepResult",
    "backend",
    "compare",
    "controller",
    "list_problems",
    "load_nominal",
    "load_problem",
    "registry",
    "render",
    "run",
    "stress",
    "sweep",
]
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    """The public name ``name``, imported from its module on first use (PEP 562)."""
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'qpbench' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from qpbench.backends.base import Backend, Status, StepResult
    from qpbench.backends.controller import Controller, controller
    from qpbench.backends.registry import backend, registry
    from qpbench.api import compare, stress, sweep
    from qpbench.experiments.compare import Comparison
    from qpbench.model.instance import Instance, SingularConfiguration
    from qpbench.model.problem import Problem
    from qpbench.model.catalog import FORMULATIONS, FORMULATIONS_OF_22, list_problems
    from qpbench.model.loading import load_nominal, load_problem
    from qpbench.model.scenario import ScenarioError
    from qpbench.report.folder import render
    from qpbench.sim.harness import RunResult, run
