"""The paper's claims (Sec. V) checked against a comparison's numbers, per backend.

:func:`check_claims` grades four claims of Hu et al.: the tip error stays
within 5 mm (Fig. 5), the RCM error within 15 mm (Fig. 6), VPRNN tracks best
and converges fastest.  Each grade is a :class:`Verdict`: agree, disagree or
not judged (where ``docs/report.md`` says the numbers cannot decide: a
crashed run, a missing metric, a start on the path for the convergence
claim), a short reason and the numbers behind it.  The page shows them
(:func:`qpbench.report.html_parts.claims_html`) in the words of
:mod:`qpbench.common.verdicts`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from qpbench.common.verdicts import NOT_CONVERGED

#: The paper's bounds (Sec. V): tip error within 5 mm (Fig. 5), RCM error within 15 mm (Fig. 6).
TIP_BOUND_MM, RCM_BOUND_MM = 5.0, 15.0
#: Relative difference under which two metrics are equal when checking "VPRNN is best".
CLAIM_RTOL = 0.01
#: Convergence times closer than this (s, one control period) are equal.
CONVERGENCE_TOL_S = 1e-3
#: The thresholds of ``convergence_time_s`` (mm, ``docs/harness.md``): tip and RCM errors below
#: them from some tick to the end.
CONVERGENCE_MM = 1.0
#: Why the convergence claim is not judged on a start on the path (``docs/report.md``), and
#: what the verdict's tooltip adds.
ON_PATH = "the runs start on the path"
ON_PATH_DETAIL = (
    "every backend converges at t = 0 from a start on the path: only an offset start "
    "(sinusoid_offset) can tell (docs/report.md)"
)


@dataclass(frozen=True)
class Verdict:
    """A claim checked on one backend, a short reason and the numbers behind it.

    ``agree`` is True (agree), False (disagree) or None: not judged, where the
    numbers cannot decide the claim (``reason`` says why).
    """

    agree: bool | None
    reason: str
    detail: str

    @property
    def judged(self) -> bool:
        """Whether the claim was graded (agree or disagree)."""
        return self.agree is not None


def within(value: float | None, bound: float, what: str) -> Verdict:
    """``value <= bound`` (mm); a missing value is not judged."""
    if value is None:
        return Verdict(None, f"no {what}", f"no {what}")
    return Verdict(
        value <= bound,
        f"{value:.3g} mm",
        f"{what} {value:.4g} mm {'<=' if value <= bound else '>'} {bound:g} mm",
    )


def starts_on_path(rows: Sequence[Mapping[str, Any]]) -> bool:
    """Whether the runs start within the convergence thresholds (:data:`CONVERGENCE_MM`).

    There "VPRNN has the fastest convergence rate" cannot be judged
    (``docs/report.md``: only an offset start such as ``sinusoid_offset``
    can).  From the start errors where the summaries have them
    (``start_tip_mm``, ``start_rcm_mm``), else from a run that converged at
    t = 0: its first tick was within both thresholds, and every run of a
    folder starts from the same state.
    """
    starts = [(r.get("start_tip_mm"), r.get("start_rcm_mm")) for r in rows]
    known = [(tip, rcm) for tip, rcm in starts if tip is not None and rcm is not None]
    if known:
        return all(max(tip, rcm) < CONVERGENCE_MM for tip, rcm in known)
    return any(r.get("convergence_time_s") == 0.0 for r in rows)


def _compare_metric(ours: float | None, theirs: float | None, lower_is_better: bool) -> str:
    """``better``, ``equal``, ``worse`` or ``n/a`` for VPRNN's value against another's.

    ``equal`` within :data:`CLAIM_RTOL`.
    """
    if ours is None or theirs is None:
        return "n/a"
    if math.isclose(ours, theirs, rel_tol=CLAIM_RTOL, abs_tol=1e-12):
        return "equal"
    return "better" if (ours < theirs) == lower_is_better else "worse"


def best_verdict(vprnn: Mapping[str, Any], other: Mapping[str, Any]) -> Verdict:
    """Claim "VPRNN has the best ability to guarantee task tracking, RCM and manipulability".

    Against ``other``.

    Agree when VPRNN is better on at least one of tip RMS, RCM RMS (lower)
    and mean mu (higher), and worse on none; equal counts as not better; not
    judged where a metric is missing (``n/a``).
    """
    keys = (
        ("tip_rms_mm", "tip RMS", True),
        ("rcm_rms_mm", "RCM RMS", True),
        ("mu_mean", "mean mu", False),
    )
    outcomes = {
        label: _compare_metric(vprnn.get(k), other.get(k), lower) for k, label, lower in keys
    }
    agree = (
        None
        if "n/a" in outcomes.values()
        else "better" in outcomes.values() and "worse" not in outcomes.values()
    )
    reason = ", ".join(
        f"{label.split()[0 if 'RMS' in label else 1]} {outcome}"
        for label, outcome in outcomes.items()
    )
    detail = ", ".join(
        f"{label} {_fmt(vprnn.get(k))} vs {_fmt(other.get(k))}: {outcomes[label]}"
        for k, label, _ in keys
    )
    return Verdict(agree, reason, detail)


def convergence_verdict(
    vprnn: Mapping[str, Any], other: Mapping[str, Any], on_path: bool = False
) -> Verdict:
    """Claim "VPRNN has the fastest convergence rate", against ``other``.

    On ``convergence_time_s`` (None: not converged).

    Agree when VPRNN converges and ``other`` converges later (by more than
    :data:`CONVERGENCE_TOL_S`) or not at all; not judged ``on_path``
    (:func:`starts_on_path`).
    """
    ours, theirs = vprnn.get("convergence_time_s"), other.get("convergence_time_s")
    detail = f"VPRNN {_fmt_time(ours)}, this backend {_fmt_time(theirs)}"
    if on_path:
        return Verdict(None, ON_PATH, f"{detail}; {ON_PATH_DETAIL}")
    if ours is None:
        return Verdict(False, f"VPRNN {NOT_CONVERGED}", detail)
    if theirs is None:
        return Verdict(True, f"this one {NOT_CONVERGED}", detail)
    if abs(ours - theirs) <= CONVERGENCE_TOL_S:
        return Verdict(False, "equal", detail)
    return Verdict(ours < theirs, "faster" if ours < theirs else "slower", detail)


def _fmt(value: Any) -> str:
    return "-" if value is None else f"{value:.4g}"


def _fmt_time(value: float | None) -> str:
    return NOT_CONVERGED if value is None else f"{value:.3f} s"


def vprnn_row(rows: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The summary of ``vprnn`` (else of the first backend named ``vprnn*``), or None."""
    named = {r["backend"]: r for r in rows}
    if "vprnn" in named:
        return named["vprnn"]
    return next((r for name, r in named.items() if name.startswith("vprnn")), None)


def check_claims(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The paper's claims (Sec. V) per backend: ``backend, tip, rcm, best, convergence`` verdicts.

    ``tip``: tip max within 5 mm; ``rcm``: RCM max within 15 mm; ``best`` and
    ``convergence``: VPRNN (:func:`vprnn_row`) against this backend (None for
    VPRNN itself or without a VPRNN run).  A crashed run (``error``) is not
    judged, nor is a comparison with a crashed VPRNN.
    """
    vprnn = vprnn_row(rows)
    on_path = starts_on_path([r for r in rows if not r.get("error")])
    table = []
    for r in rows:
        # VPRNN's row where this is another backend, else None
        ours = vprnn if vprnn is not None and r["backend"] != vprnn["backend"] else None
        crashed = _crashed(r) or _crashed(ours)
        table.append(
            {
                "backend": r["backend"],
                "tip": _crashed(r) or within(r.get("tip_max_mm"), TIP_BOUND_MM, "tip max"),
                "rcm": _crashed(r) or within(r.get("rcm_max_mm"), RCM_BOUND_MM, "RCM max"),
                "best": (crashed or best_verdict(ours, r)) if ours is not None else None,
                "convergence": (crashed or convergence_verdict(ours, r, on_path))
                if ours is not None
                else None,
            }
        )
    return table


def _crashed(row: Mapping[str, Any] | None) -> Verdict | None:
    """Not judged, for a run that crashed; None for one that ran."""
    if row is None or not row.get("error"):
        return None
    return Verdict(None, f"{row['backend']} crashed", str(row["error"]))
