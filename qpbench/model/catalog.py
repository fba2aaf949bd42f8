"""What the command line lists without building a problem: scenarios, descriptions, formulations.

Light on purpose (``tomllib`` only): ``qpbench --help`` and ``qpbench list``
import this and never CasADi, Pinocchio or SciPy (issue 24).
:mod:`qpbench.model.scenario` validates a file fully when it is loaded.
"""

from __future__ import annotations

import tomllib

from qpbench.model.paths import problems_dir

#: The formulations of (22) itself (the tolerance suite and the instance benchmark cover these).
FORMULATIONS_OF_22 = ("paper", "projected", "condensed")
#: Every formulation: (22)'s, ``soft``, which relaxes its tip rows, ``hierarchy``, the levels of
#: the strict hierarchy as one QP's data, and ``vfi``, the RCM as a vector-field inequality
#: (docs/problem.md).
FORMULATIONS = (*FORMULATIONS_OF_22, "soft", "hierarchy", "vfi")


def list_problems() -> list[str]:
    """Names of the scenario files shipped in ``problems/``."""
    return sorted(p.stem for p in problems_dir().glob("*.toml"))


def description(name: str) -> str:
    """The ``description`` of shipped scenario ``name``, read without validating the file.

    Raises ``ValueError`` naming the file where it is not TOML or the
    description is not a string.
    """
    path = problems_dir() / f"{name}.toml"
    try:
        text = tomllib.loads(path.read_text()).get("description", "")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    if not isinstance(text, str):
        raise ValueError(f"{path}: description: expected a string")
    return text
