"""The stress suite's defaults and folders' names, perf's formulations: for the CLI.

Light on purpose: ``qpbench --help`` imports this and no experiment (issue 24);
:mod:`qpbench.experiments.stress` runs the suite.
"""

from __future__ import annotations

from pathlib import Path

#: The stress scenarios of ``problems/``, in the order of ``docs/scenarios.md``.
STRESS_SCENARIOS = (
    "fast",
    "unreachable",
    "start_moving",
    "near_limit",
    "singular",
    "disturbance",
    "noise",
    "payload",
)
#: The formulations the suite compares by default: (22) as the benchmark runs it, the one that
#: degrades gracefully (the strict-priority backends read the tasks of either), the strict
#: hierarchy's own (its backends' sweeps run there), and the RCM as a tolerance (the backends of
#: equality tasks refuse it: :func:`qpbench.experiments.stress.takers`).
STRESS_FORMULATIONS = ("projected", "soft", "hierarchy", "vfi")


def scenario_name(scenario: str) -> str:
    """A ``--scenarios`` entry as the suite names it: a scenario of ``problems/``, a TOML's stem."""
    return Path(scenario).stem if scenario.endswith(".toml") else scenario


#: The formulations with a naive path in ``qpbench perf``: those of (22) with psi
#: (:func:`qpbench.experiments.perf.naive_qp` builds ``paper`` or ``projected``). ``perf``
#: times every formulation; on the others the backends are timed against each other only.
NAIVE_FORMULATIONS = ("paper", "projected")


def folder(out: Path, scenario: str, formulation: str) -> Path:
    """The compare folder of ``scenario`` (:func:`scenario_name`) in ``formulation``."""
    return Path(out) / f"{scenario_name(scenario)}-{formulation}"
