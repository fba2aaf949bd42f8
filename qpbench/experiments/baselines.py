"""The μ-gain baselines of a comparison: whose h0 = 0 run each backend's ``mu_gain_pct`` takes.

``mu_gain_pct`` (``docs/harness.md``) compares a run's mean manipulability
with that of an h0 = 0 run (:func:`qpbench.sim.harness.baseline_mu_mean`).
The modes (:data:`~qpbench.experiments.default_set.MU_GAIN_MODES`):

- ``qp`` (the default): one h0 = 0 run of
  :data:`~qpbench.experiments.default_set.BASELINE_BACKEND`, shared by every
  exact QP backend (``Backend.is_qp``: they solve the same QP, whose h0 = 0
  run's mean μ does not depend on the solver beyond its accuracy, measured
  in ``docs/performance.md``, "The first hour"); the other backends (neural
  dynamics, baselines, strict priorities) are other controllers, whose h0 = 0
  run is their own and does depend on them: their ``mu_gain_pct`` is null,
  on request with ``all``;
- ``all``: every backend its own h0 = 0 run;
- ``none``: no h0 = 0 run, ``mu_gain_pct`` null.

A baseline is a task of its own (``Task(backend, seed, baseline=True)``),
recorded in ``DIR/baselines/<backend>/<seed>.json`` with the folder's
configuration, so a resumed comparison reuses it; :class:`Joiner` holds
each run until its baseline is in, and every record says which baseline it
took (``mu_baseline_backend``, ``mu_baseline``: the h0 = 0 run's mean μ).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from qpbench.backends.registry import registry
from qpbench.experiments.default_set import BASELINE_BACKEND
from qpbench.sim import metrics

#: (baseline backend, seed): the key of an h0 = 0 run.
Key = tuple[str, int]


def shared_backend(names: Sequence[str]) -> str | None:
    """The backend of mode ``qp``'s shared h0 = 0 run.

    :data:`~qpbench.experiments.default_set.BASELINE_BACKEND`, else the first exact QP backend of
    ``names``; None if there is neither.
    """
    found = registry()
    if BASELINE_BACKEND in found.names():
        return BASELINE_BACKEND
    return next((name for name in names if _is_qp(name)), None)


def references(names: Sequence[str], mode: str, shared: str | None) -> dict[str, str | None]:
    """``backend -> the backend whose h0 = 0 run gives its mu_gain_pct`` in ``mode``.

    ``shared`` is mode ``qp``'s (:func:`shared_backend`), None for the backends that are no exact
    QP solver there; empty for mode ``none``.
    """
    if mode == "none":
        return {}
    if mode == "all":
        return {name: name for name in names}
    return {name: shared if _is_qp(name) else None for name in names}


def _is_qp(name: str) -> bool:
    """Whether backend ``name`` is an exact solver of the formulation's QP (``Backend.is_qp``)."""
    return bool(getattr(registry().factory(name), "is_qp", True))


def combined(
    record: dict[str, Any], baseline: dict[str, Any] | None, backend: str
) -> dict[str, Any]:
    """A run's record with ``mu_gain_pct`` against ``backend``'s h0 = 0 run ``baseline``.

    And which baseline it took (``mu_baseline_backend``, ``mu_baseline``); or the crash of
    either run.
    """
    if baseline is None or record.get("error"):
        return record
    if baseline.get("error"):
        return {**record, "error": f"mu baseline: {baseline['error']}"}
    mu = baseline["mu_baseline"]
    return {**metrics.with_mu_gain(record, mu), "mu_baseline_backend": backend, "mu_baseline": mu}


@dataclass
class Joiner:
    """Joins runs and their baselines as the tasks finish, in any order.

    ``references`` maps a run's backend to its baseline's backend (:func:`references`; a backend
    missing from it, or mapped to None, takes none); ``known`` holds the baselines finished
    earlier (records of :meth:`~qpbench.experiments.folders.ResultFolder.baseline`).
    """

    references: dict[str, str | None]
    known: dict[Key, dict[str, Any]] = field(default_factory=dict)
    waiting: dict[Key, list[tuple[dict[str, Any], Any]]] = field(default_factory=dict)

    def add(
        self, backend: str, seed: int, baseline: bool, record: dict[str, Any], series: Any = None
    ) -> list[tuple[dict[str, Any], Any]]:
        """A finished task: the runs (record, series) it completes, each with its μ gain."""
        if baseline:
            self.known[(backend, seed)] = record
            return [
                (combined(run, record, backend), data)
                for run, data in self.waiting.pop((backend, seed), [])
            ]
        if backend not in self.references:
            return [(record, series)]
        reference = self.references[backend]
        if reference is None:  # mode qp, no exact QP solver: no baseline of its own unless asked
            return [({**record, "mu_baseline_backend": None, "mu_baseline": None}, series)]
        if (reference, seed) in self.known:
            return [(combined(record, self.known[(reference, seed)], reference), series)]
        self.waiting.setdefault((reference, seed), []).append((record, series))
        return []
