"""DAQP's exit flags in words, shared by ``daqp-native`` and the compiled tick.

The compiled tick: :mod:`qpbench.backends.compiled_tick`.

The words are matched against :data:`qpbench.backends.solution.FAILURE_WORDS` by the
status rule: a flag whose word names a failure makes a failed step, any
other unsuccessful flag an inaccurate one.
"""

from __future__ import annotations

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


def status_text(flag: int) -> str:
    """DAQP's exit flag ``flag`` in words (``exit flag N`` for one DAQP does not document)."""
    return EXIT_FLAGS.get(flag, f"exit flag {flag}")


def failure_message(stage: str, flag: int) -> str:
    """Why DAQP refused to set up or update (``stage``), from its exit flag.

    Worded ``daqp setup failed: ...``.
    """
    return f"daqp {stage} failed: {EXIT_FLAGS.get(flag, flag)}"
