"""The words of every verdict, defined once for the terminal, the Markdown files and report.html.

A run is :data:`SAFE` or :data:`UNSAFE` (``docs/harness.md``, "Safety keys"),
:data:`CONVERGED` or :data:`NOT_CONVERGED` (both errors below 1 mm to the
end, ``convergence_time_s``); a claim of the paper is graded :data:`AGREE`,
:data:`DISAGREE` or :data:`NOT_JUDGED` where the docs say it cannot be judged
(``docs/report.md``).  A missing value reads :data:`MISSING` everywhere.
"""

from __future__ import annotations

SAFE, UNSAFE = "safe", "UNSAFE"
CONVERGED, NOT_CONVERGED = "converged", "not converged"
AGREE, DISAGREE, NOT_JUDGED = "agree", "disagree", "not judged"
MISSING = "-"


def safety_word(safe: bool | None) -> str:
    """:data:`SAFE`, :data:`UNSAFE`, or :data:`MISSING` for a summary without the key."""
    if safe is None:
        return MISSING
    return SAFE if safe else UNSAFE


def agreement_word(agree: bool | None) -> str:
    """:data:`AGREE`, :data:`DISAGREE`, or :data:`NOT_JUDGED` (``None``: it cannot be judged)."""
    if agree is None:
        return NOT_JUDGED
    return AGREE if agree else DISAGREE
