"""qpbench: benchmark of solvers for the hierarchical QP (22) of a surgical robot.

Implements the controller of Hu et al., "Hierarchical optimization control
of redundant manipulator for robot-assisted minimally invasive surgery"
(tool-tip tracking, RCM at the trocar, manipulability) on a KUKA LWR4+.
"""

from qpbench.backend import Backend, Status, StepResult
from qpbench.compare import Comparison, compare
from qpbench.controller import Controller, controller
from qpbench.harness import RunResult, run
from qpbench.problem import Instance, Problem, SingularConfiguration, list_problems, load_nominal, load_problem
from qpbench.registry import backend, backends
from qpbench.scenario import FORMULATIONS, FORMULATIONS_OF_22, ScenarioError
from qpbench.sweep import sweep

__all__ = [
    "Backend",
    "Controller",
    "Status",
    "StepResult",
    "backend",
    "backends",
    "compare",
    "Comparison",
    "controller",
    "FORMULATIONS",
    "FORMULATIONS_OF_22",
    "Instance",
    "Problem",
    "RunResult",
    "ScenarioError",
    "SingularConfiguration",
    "list_problems",
    "load_nominal",
    "load_problem",
    "run",
    "sweep",
]
__version__ = "0.1.0"
