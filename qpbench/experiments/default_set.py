"""What ``qpbench compare`` runs unless told otherwise: its default backends and μ-gain mode.

:data:`DEFAULT_BACKENDS` is the one place of the default set (``compare
--solvers default``, ``qpbench.compare(problem, "default")``): one backend per
family and the recommended ones, each with why it is there, chosen with the
run times measured in ``docs/performance.md`` ("The first hour") so that the
README's command takes a few single runs, not the 41 of every backend with
every h0 = 0 run (``--solvers all --mu-gain all``); ``docs/cli.md`` says why
the others are left out.  :func:`default_backends` keeps those available here
that solve a formulation (``Backend.refusal``) and says why it left the
others out.

This module imports nothing heavy at its top (the CLI's ``--help`` reads it).
"""

from __future__ import annotations


#: The default set, in table order: backend -> why it is in the set (docs/cli.md).
DEFAULT_BACKENDS: dict[str, str] = {
    "daqp-compiled": "the recommended tick: DAQP with the whole tick compiled to C, the fastest",
    "daqp-native": "the recommended exact solver (dual active set, warm started)",
    "osqp-native": "ADMM (first order)",
    "proxsuite-native": "proximal augmented Lagrangian",
    "clarabel-native": "interior point",
    "vprnn": "the paper's neural dynamics (26)-(29)",
    "rnn": "the paper's RNN baseline (Jin et al. 2017, Table I)",
    "nullspace": "the classical task-priority baseline",
    "daqp-hqp-compiled": "strict priorities RCM > tip > manipulability (DAQP's hierarchical QP "
    "in C: the priorities of lex:daqp-native at a fraction of its run time)",
}

#: ``--mu-gain`` modes (:mod:`qpbench.experiments.baselines`): ``qp`` one h0 = 0 run of
#: :data:`BASELINE_BACKEND` shared by every exact QP backend (the others' gain is null: their h0 = 0
#: run is their own), ``all`` each backend its own, ``none`` no ``mu_gain_pct``.
MU_GAIN_MODES = ("qp", "all", "none")

#: The exact QP backend whose h0 = 0 run is the shared baseline of mode ``qp`` (the first exact QP
#: backend compared where it is unavailable): it solves the h0 = 0 instances of every formulation
#: measured, where some others fail (docs/performance.md, "The first hour").
BASELINE_BACKEND = "daqp-native"


def default_backends(formulation: str) -> tuple[list[str], dict[str, str]]:
    """The default set's backends available here that solve ``formulation``.

    Returns the names, in :data:`DEFAULT_BACKENDS` order, and ``name -> why`` for those left
    out (unavailable here, or refusing the formulation).
    """
    from qpbench.backends.registry import registry

    found, kept, left_out = registry(), [], {}
    for name in DEFAULT_BACKENDS:
        try:
            why = found.refusal(name, formulation)
        except ValueError as exc:
            why = str(exc)
        if why:
            left_out[name] = why
        else:
            kept.append(name)
    return kept, left_out


def mu_gain_mode(value: str | bool) -> str:
    """``value`` as a mode of :data:`MU_GAIN_MODES` (True: ``all``, False: ``none``, as before).

    ``ValueError`` naming ``--mu-gain`` for anything else.
    """
    if isinstance(value, bool):
        return "all" if value else "none"
    if value not in MU_GAIN_MODES:
        raise ValueError(f"--mu-gain: expected one of {', '.join(MU_GAIN_MODES)}, got {value!r}")
    return value
