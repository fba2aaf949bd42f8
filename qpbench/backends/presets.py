"""How each QP solver takes the accuracy presets of :data:`qpbench.backends.base.PRESETS`.

One table, :data:`TOLERANCES`, used by the qpsolvers flavours of the
backends and by the native ones alike (qpbenchmark's choices: absolute
tolerance eps, relative tolerance 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from qpbench.backends.base import PRESETS


@dataclass(frozen=True)
class Keywords:
    """How a solver takes an accuracy: keywords set to eps_abs, to eps_rel (0), extras.

    ``default`` is the absolute accuracy the solver's own defaults aim at;
    it is the status threshold of preset ``default``.
    """

    abs: tuple[str, ...]
    rel: tuple[str, ...] = ()
    default: float = 1e-6
    extra: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


#: Preset keywords per solver, by qpsolvers name (qpbenchmark's choices:
#: absolute tolerance eps, relative tolerance 0).  Native backends use the
#: same solver settings under the same names.
TOLERANCES: Mapping[str, Keywords] = MappingProxyType(
    {
        # OSQP's default rule is eps_abs + eps_rel * (data norm), 1e-3 each: residuals reach ~3e-3
        # on (22).
        "osqp": Keywords(abs=("eps_abs",), rel=("eps_rel",), default=1e-2),
        # ProxQP ignores its duality-gap tolerances unless asked to check the gap.
        "proxqp": Keywords(
            abs=("eps_abs", "eps_duality_gap_abs"),
            rel=("eps_rel", "eps_duality_gap_rel"),
            default=1e-5,
            extra=MappingProxyType({"check_duality_gap": True}),
        ),
        "clarabel": Keywords(abs=("tol_feas", "tol_gap_abs"), rel=("tol_gap_rel",), default=1e-8),
        "piqp": Keywords(
            abs=("eps_abs", "eps_duality_gap_abs"),
            rel=("eps_rel", "eps_duality_gap_rel"),
            default=1e-8,
        ),
        "daqp": Keywords(abs=("primal_tol", "dual_tol"), default=1e-6),
        # Goldfarb-Idnani dual active set: a direct method without tolerance settings.
        "quadprog": Keywords(abs=(), default=1e-9),
        "highs": Keywords(
            abs=("primal_feasibility_tolerance", "dual_feasibility_tolerance"), default=1e-7
        ),
        "qpalm": Keywords(abs=("eps_abs",), rel=("eps_rel",), default=1e-4),
        "scs": Keywords(abs=("eps_abs",), rel=("eps_rel",), default=1e-4),
        "cvxopt": Keywords(abs=("feastol",), default=1e-7),
        "ecos": Keywords(abs=("feastol",), default=1e-8),
        "gurobi": Keywords(abs=("FeasibilityTol", "OptimalityTol"), default=1e-6),
    }
)

#: Status threshold at preset ``default`` for a solver missing from :data:`TOLERANCES`.
UNKNOWN_DEFAULT_ACCURACY = 1e-6


def default_accuracy(solver: str) -> float:
    """Absolute accuracy that ``solver``'s default settings aim at."""
    keywords = TOLERANCES.get(solver)
    return UNKNOWN_DEFAULT_ACCURACY if keywords is None else keywords.default


def solver_options(solver: str, preset: str) -> dict[str, Any]:
    """Solver keywords of ``preset`` for ``solver`` (empty for ``default``).

    Raises ``ValueError`` for a preset other than ``default`` on a solver
    whose tolerance keywords are not in :data:`TOLERANCES`.
    """
    eps = PRESETS[preset]
    if eps is None:
        return {}
    if solver not in TOLERANCES:
        raise ValueError(
            f"solver {solver!r} has no known tolerance keywords: use preset 'default' and options"
        )
    keywords = TOLERANCES[solver]
    return {**{k: eps for k in keywords.abs}, **{k: 0.0 for k in keywords.rel}, **keywords.extra}


def merged_options(
    backend: str,
    solver: str,
    preset: str,
    given: Any,
    tuned: Mapping[str, Any] = MappingProxyType({}),
) -> dict[str, Any]:
    """A backend's native solver options: ``tuned``, then ``preset``'s, then the user's.

    ``tuned`` is the backend's own choice (e.g. ``hierarchy.DAQP_TUNED``), the
    preset's keywords come from :func:`solver_options`, ``given`` is the
    backend's ``options`` setting (None or a table), which wins. The one merge
    rule of every backend with native options.

    Raises ``ValueError`` naming the backend if ``given`` is not a table.
    """
    given = {} if given is None else given
    if not isinstance(given, Mapping):
        raise ValueError(
            f"backend {backend!r}: setting options must be a table of {solver} options, "
            f"got {given!r}"
        )
    return {**tuned, **solver_options(solver, preset), **given}
