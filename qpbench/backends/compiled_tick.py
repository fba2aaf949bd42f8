"""The whole control tick in C: the generated QP of (22), a persistent DAQP workspace.

Residuals and status are computed in C too.

One C function per problem and formulation, ``qpbench_controller_tick(q,
qdot_prev, t) -> qdot, status, residuals, iterations, mu``: it evaluates the
CasADi function of :mod:`qpbench.model.qp` (the problem's own, code-generated),
loads the QP into a DAQP workspace kept in C between ticks (warm start: the
working set of the last tick; a failed warm attempt is retried from scratch
within the tick, and the tick after a failed one starts from scratch, as
``daqp-native`` does), solves it, computes qpsolvers' residuals
(:func:`qpbench.backends.solution.packed_residual_function`, generated too)
and applies the status rule of :func:`qpbench.backends.solution.step_result` (``docs/backends.md``).

The sources are a hand-written template in ``qpbench/c/`` plus two
generated files (:func:`generate`): ``qpbench_casadi.c``/``.h`` (CasADi's
code of both functions) and ``qpbench_model.h`` (sizes, the inputs of the QP
function by name, the DAQP exit flags that mean failure, and optionally the
problem's constants).  :func:`build` compiles them into a shared library
cached like :mod:`qpbench.model.codegen` (keyed by the sources' hash, written
atomically), linked against the DAQP of the casadi wheel (:func:`daqp_location`)
with an rpath, so that it loads without ``LD_LIBRARY_PATH``;
:func:`export_controller` writes the same sources, the constants baked in,
for a program without Python (``docs/deploy.md``).

casadi's DAQP is an older release than the ``daqp`` package of
``daqp-native`` (it has no ``eq_reduction``): :data:`DAQP_SETTINGS` aligns
the settings they share, and the differences are in ``docs/backends.md``.
"""

from __future__ import annotations

import hashlib
import math
import subprocess
import tempfile
import warnings
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import casadi as ca
import numpy as np

from qpbench.model.codegen import build_library, cache_dir, densified, find_compiler
from qpbench.backends.c_sources import DAQP_SETTINGS, QP_TICK, DaqpLocation, Flavour
from qpbench.backends.daqp_flags import EXIT_FLAGS
from qpbench.backends.hierarchy import DAQP_TUNED
from qpbench.model.scenario import CONDENSED_FORMS
from qpbench.model.instance import (
    CONVEXITY_MARGIN,
    QP_FIELDS,
    SINGULAR_MU,
    qp_data_layout,
)
from qpbench.backends.solution import FAILURE_WORDS, packed_residual_function
from qpbench.backends.presets import default_accuracy

if TYPE_CHECKING:
    from qpbench.model.problem import Problem

#: Inputs of the QP function that the tick knows, by name; ``qdot_prev`` is optional.
QP_INPUTS = ("q_state", "qdot_prev", "t", "params")
#: Outputs of the QP function that the tick reads.
QP_READ = (*QP_FIELDS, "mu", "checksum", "convexity")

#: Codes of ``qpbench_tick_info.status`` and ``.reason`` (qpbench_controller.h).
SOLVED, INACCURATE, FAILED = 0, 1, 2
OK, BAD_INPUT, NO_PARAMS, SINGULAR, NONFINITE_DATA, NAN_BOUND, CROSSED_BOX, NOT_CONVEX = range(8)
SETUP_FAILED, UPDATE_FAILED, NO_SOLUTION, SOLVER_FAILED, NOT_CONVERGED, RESIDUALS, LEVEL_FAILED = (
    range(8, 15)
)
#: Reasons found before DAQP runs, on the state or the data (the warm start is kept).
BEFORE_DAQP = (BAD_INPUT, NO_PARAMS, SINGULAR, NONFINITE_DATA, NAN_BOUND, CROSSED_BOX, NOT_CONVEX)

#: ``qpbench_tick_info`` as a numpy record (C layout: seven ints, then doubles).
INFO = np.dtype(
    [
        ("status", np.intc),
        ("reason", np.intc),
        ("index", np.intc),
        ("exitflag", np.intc),
        ("iterations", np.intc),
        ("setup", np.intc),
        ("retried", np.intc),
        ("primal_residual", float),
        ("dual_residual", float),
        ("duality_gap", float),
        ("tip_residual", float),
        ("rcm_residual", float),
        ("mu", float),
        ("model_us", float),
        ("solve_us", float),
        ("daqp_us", float),
    ],
    align=True,
)


class TickInfo(NamedTuple):
    """What one compiled tick reports (``qpbench_tick_info``); times in µs, C clock."""

    status: int
    reason: int
    # The C record's field name; it shadows tuple.index, which nothing here calls.
    index: int  # type: ignore[assignment]
    exitflag: int
    iterations: int
    setup: int
    retried: int
    primal_residual: float
    dual_residual: float
    duality_gap: float
    tip_residual: float
    rcm_residual: float
    mu: float
    model_us: float
    solve_us: float
    daqp_us: float


def failure_flags() -> list[int]:
    """DAQP exit flags whose status names a failure: failed, not inaccurate.

    See :data:`qpbench.backends.solution.FAILURE_WORDS`.
    """
    return [
        flag
        for flag, word in EXIT_FLAGS.items()
        if flag <= 0 and any(w in word.lower() for w in FAILURE_WORDS)
    ]


def _inputs(function: ca.Function) -> dict[str, int]:
    """Index of each input of the QP function by name; ValueError for one the tick does not know."""
    names = function.name_in()
    unknown = [n for n in names if n not in QP_INPUTS]
    missing = [n for n in QP_INPUTS if n != "qdot_prev" and n not in names]
    if unknown or missing:
        raise ValueError(
            f"QP function {function.name()}: inputs {names}; the compiled tick takes {QP_INPUTS} "
            f"(unknown {unknown}, missing {missing})"
        )
    return {name: (names.index(name) if name in names else -1) for name in QP_INPUTS}


def generate(
    problem: "Problem", bake: bool = False, accuracy: float | None = None
) -> dict[str, str]:
    """The generated sources of ``problem``'s tick, by file name.

    ``qpbench_casadi.c``/``.h``: CasADi's code of the problem's QP function
    (``problem.evaluator.function``) and of the residual function; ``qpbench_model.h``:
    sizes and names.  With ``bake``, the problem's constants (``params``) and
    ``accuracy`` are compiled in as defaults (an export); otherwise they are
    set at run time and the sources depend on the formulation only.
    """
    qp = problem.evaluator.function
    n, m = qp.size1_out(qp.index_out("P")), qp.size1_out(qp.index_out("A"))
    residuals = densified(packed_residual_function(n, m))
    generator = ca.CodeGenerator("qpbench_casadi.c", {"with_header": True})
    generator.add(qp)
    generator.add(residuals)
    with tempfile.TemporaryDirectory() as tmp:
        generator.generate(f"{tmp}/")
        casadi_files = {
            name: (Path(tmp) / name).read_text()
            for name in ("qpbench_casadi.c", "qpbench_casadi.h")
        }
    return {**casadi_files, "qpbench_model.h": model_header(problem, residuals, bake, accuracy)}


def c_double(value: float) -> str:
    """``value`` as a C double literal.

    ``INFINITY`` for an infinite one (an acceleration bound that is off).
    """
    value = float(value)
    if math.isinf(value):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    if math.isnan(value):
        return "NAN"
    return repr(value)


def model_header(
    problem: "Problem", residuals: ca.Function, bake: bool, accuracy: float | None
) -> str:
    """``qpbench_model.h``: sizes, the QP function's inputs and outputs by name, status table."""
    qp = problem.evaluator.function
    n, m = qp.size1_out(qp.index_out("P")), qp.size1_out(qp.index_out("A"))
    inputs = _inputs(qp)
    failures = " || ".join(f"(flag) == {flag}" for flag in failure_flags()) or "0"
    defines = {
        "QPBENCH_PROBLEM": f'"{problem.name}"',
        "QPBENCH_FORMULATION": f'"{problem.formulation}"',
        "QPBENCH_NQ": qp.nnz_in(inputs["q_state"]),
        "QPBENCH_NX": n,
        "QPBENCH_NEQ": m,
        "QPBENCH_NDATA": sum(size for _, size in qp_data_layout(n, m).values()),
        "QPBENCH_NPARAMS": qp.nnz_in(inputs["params"]),
        "QPBENCH_MU_MIN": repr(SINGULAR_MU) if problem.formulation in CONDENSED_FORMS else "(-1.0)",
        "QPBENCH_CONVEXITY_MARGIN": repr(CONVEXITY_MARGIN),
        "QPB_QP": qp.name(),
        "QPB_RES": residuals.name(),
        **{
            f"QPB_{f}_SZ_{k}": f"{fn.name()}_SZ_{k}"
            for f, fn in (("QP", qp), ("RES", residuals))
            for k in ("ARG", "RES", "IW", "W")
        },
        **{f"QPB_IN_{name.upper()}": index for name, index in inputs.items()},
        **{f"QPB_OUT_{name.upper()}": qp.index_out(name) for name in QP_READ},
        "QPB_FLAG_IS_FAILURE(flag)": f"({failures})",
        "QPB_ACCURACY": repr(accuracy if accuracy is not None else default_accuracy("daqp")),
        **{f"QPB_DAQP_{k.upper()}": repr(v) for k, v in {**DAQP_SETTINGS, **DAQP_TUNED}.items()},
    }
    if bake:
        defines["QPB_PARAMS"] = "{" + ", ".join(c_double(v) for v in problem.params) + "}"
    lines = [
        f"/* Generated by qpbench for problem {problem.name}, formulation {problem.formulation}: "
        "do not edit. */",
        "#ifndef QPBENCH_MODEL_H",
        "#define QPBENCH_MODEL_H",
        "#include <math.h>",
        '#include "qpbench_casadi.h"',
        *(f"#define {k} {v}" for k, v in defines.items()),
        "#endif",
        "",
    ]
    return "\n".join(lines)


def build(problem: "Problem", flavour: Flavour = QP_TICK) -> Path | None:
    """The compiled tick of ``problem``'s formulation: a cached shared library.

    None without a C compiler.

    Keyed by the hash of every source and of the DAQP it links; compiled
    atomically (:func:`qpbench.model.codegen.build_library`).  The path is kept on
    the problem's QP evaluator (``problem.evaluator.tick_libraries``), so that later
    backends of the same problem skip the code generation.  Without a
    compiler, without the DAQP the flavour links, or if compiling fails, it
    warns (as :mod:`qpbench.model.codegen` does) and returns None: the caller falls
    back to the Python path.
    """
    known = getattr(problem.evaluator, "tick_libraries", {}).get(flavour.name)
    if known is not None and known.exists():
        return known
    try:
        daqp = flavour.locate()
    except (FileNotFoundError, ValueError, ImportError) as exc:
        warnings.warn(
            f"no compiled {flavour.name} tick ({exc}): running the Python path instead",
            stacklevel=2,
        )
        return None
    sources = {**generate(problem), **flavour.sources()}
    digest = hashlib.sha256(
        repr((sorted(sources.items()), daqp.flags, daqp.identity)).encode()
    ).hexdigest()[:16]
    library = cache_dir() / f"tick_{flavour.name}_{problem.evaluator.function.name()}_{digest}.so"
    if not library.exists() and not _compiled(sources, library, daqp):
        return None
    if not hasattr(problem.evaluator, "tick_libraries"):
        problem.evaluator.tick_libraries = {}
    problem.evaluator.tick_libraries[flavour.name] = library
    return library


def _compiled(sources: dict[str, str], library: Path, daqp: DaqpLocation) -> bool:
    """Compile ``sources`` into ``library`` against ``daqp``.

    False (with a warning) where it cannot.
    """
    compiler = find_compiler()
    if compiler is None:
        warnings.warn(
            "no C compiler found: the compiled tick runs its backend's Python path instead "
            "(slower)",
            stacklevel=3,
        )
        return False
    try:
        build_library(sources, library, compiler, daqp.flags)
    except (OSError, subprocess.CalledProcessError) as exc:
        detail = (getattr(exc, "stderr", b"") or b"").decode(errors="replace").strip()
        warnings.warn(
            f"compiling the tick failed ({exc}{': ' + detail[:500] if detail else ''}); falling "
            "back to the backend's Python path",
            stacklevel=3,
        )
        return False
    return True


def hierarchy_problem(problem: "Problem", acceleration_bounds: bool = True) -> "Problem":
    """``problem`` in the ``hierarchy`` formulation, with the acceleration bounds where asked for.

    The hierarchy's tick solves this problem whatever the scenario's
    formulation, as ``daqp-hqp`` reads the tasks of any formulation
    (:func:`qpbench.backends.lexicographic.task_box`: the bounds are on where the
    setting or the formulation asks for them).
    """
    bounded = acceleration_bounds or problem.accelerations_bounded
    if problem.formulation == "hierarchy" and problem.accelerations_bounded == bounded:
        return problem
    return replace(problem.with_formulation("hierarchy"), acceleration_bounds=bounded)
