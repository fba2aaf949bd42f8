"""DAQP's exit flags in words, shared by ``daqp-native`` and the compiled tick.

The compiled tick: :mod:`qpbench.backends.compiled_tick`.

The words are matched against :data:`qpbench.backends.solution.FAILURE_WORDS` by the
status rule: a flag whose word names a failure makes a failed step, any
other unsuccessful flag an inaccurate one.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any, Mapping

#: DAQP exit flags (https://darnstrom.github.io/daqp/parameters) as words of
#: :data:`qpbench.backends.solution.FAILURE_WORDS`.
EXIT_FLAGS = {
    5: "feasible",
    4: "solved (inexact)",
    3: "constrained point",
    2: "soft optimal",
    1: "solved",
    -1: "primal infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "non convex",
    -6: "error: overdetermined initial active set",
    -7: "time limit",
    -8: "error: unsupported problem",
}
#: DAQP's constraint type of an equality row (active and immutable).
EQUALITY = 5
#: DAQP settings of ``daqp-native`` and ``qpsolvers:daqp`` that differ from DAQP's defaults:
#: ``eq_reduction`` 0 (automatic) -> 1 (on).  Automatic, a warm update (``daqp-native``) keeps
#: its working set unreduced, and qpsolvers' ``daqp.solve`` call, which gives the equality rows
#: the lower bound -1e30 (``daqp-native`` gives b), reads "primal infeasible" on feasible ``vfi``
#: ticks, which the same call solves with ``eq_reduction`` 1 or with ``blower = b``
#: (``docs/backends.md``).
QP_TUNED: Mapping[str, Any] = MappingProxyType({"eq_reduction": 1})


def status_text(flag: int) -> str:
    """DAQP's exit flag ``flag`` in words (``exit flag N`` for one DAQP does not document)."""
    return EXIT_FLAGS.get(flag, f"exit flag {flag}")


def failure_message(stage: str, flag: int) -> str:
    """Why DAQP refused to set up or update (``stage``), from its exit flag.

    Worded ``daqp setup failed: ...``.
    """
    return f"daqp {stage} failed: {EXIT_FLAGS.get(flag, flag)}"
