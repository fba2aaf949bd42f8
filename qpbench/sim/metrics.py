"""The metrics of a closed-loop run, from its per-tick series.

``docs/harness.md`` defines every key.

:func:`metrics` turns the series that :func:`qpbench.sim.harness.simulate`
recorded into the summary: tip and RCM errors (|E_end|, |E_rcm| of (2)),
manipulability (5) and its gain over the h0 = 0 run, convergence time,
solve and tick latencies, and the safety keys (:mod:`qpbench.sim.safety`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from qpbench.backends.base import Status
from qpbench.common.files import json_ready
from qpbench.common.timing import percentiles
from qpbench.model.kinematics import rcm_cross
from qpbench.model.problem import Problem
from qpbench.sim.safety import SAFETY_KEYS, JointLimits, safety_metrics

if TYPE_CHECKING:
    from qpbench.sim.harness import _Series


#: Codes of the ``status`` series.
STATUS_NAMES = ("solved", "inaccurate", "failed")


STATUS_CODE = {Status.SOLVED: 0, Status.INACCURATE: 1, Status.FAILED: 2}


#: Summary keys whose values are wall-clock timings (they differ between identical runs).
TIMING_KEYS = (
    "solve_us_median",
    "solve_us_p95",
    "solve_us_p99",
    "solve_us_max",
    "tick_us_median",
    "tick_us_p99",
)


#: The metric keys of ``RunResult.summary``, stable and documented in ``docs/harness.md``.
METRIC_KEYS = (
    "tip_rms_mm", "tip_max_mm", "tip_final_mm", "tip_rms_steady_mm", "tip_max_steady_mm",
    "rcm_rms_mm", "rcm_max_mm", "rcm_rms_steady_mm", "rcm_max_steady_mm",
    "mu_mean", "mu_min", "mu_gain_pct", "convergence_time_s",
    *TIMING_KEYS,
    "failures", "first_failure", *SAFETY_KEYS,
)  # fmt: skip


#: The keys that identify a run in ``RunResult.summary``.
ID_KEYS = ("problem", "backend", "formulation", "plant", "duration_s", "seed", "ticks")


def mu_gain_pct(mu_mean: float | None, baseline: float | None) -> float | None:
    """``100 (mu_mean / baseline - 1)``: the manipulability gained by h0.

    None without both means.
    """
    return 100.0 * (mu_mean / baseline - 1.0) if baseline and mu_mean is not None else None


def with_mu_gain(summary: dict[str, Any], baseline: float | None) -> dict[str, Any]:
    """``summary`` (of :func:`run`) with ``mu_gain_pct``.

    Against :func:`baseline_mu_mean`'s ``baseline``.
    """
    return {**summary, "mu_gain_pct": json_ready(mu_gain_pct(summary["mu_mean"], baseline))}


def metrics(
    rec: _Series,
    problem: Problem,
    failures: list[tuple[float, str]],
    tip_threshold_mm: float = 1.0,
    rcm_threshold_mm: float = 1.0,
    mu_baseline: float | None = None,
) -> dict[str, Any]:
    """The summary metrics of a recorded run (definitions in ``docs/harness.md``)."""
    tip_err, rcm_err = tip_error_mm(rec), rcm_error_mm(rec, problem)
    start = convergence_index(tip_err < tip_threshold_mm, rcm_err < rcm_threshold_mm)
    converged = start is not None
    steady = slice(start, None)
    mu = rec.mu[np.isfinite(rec.mu)]
    mu_mean = finite_mean(rec.mu)
    thresholds = dataclasses.asdict(problem.sections.safety)
    limits = JointLimits(problem.q_min, problem.q_max, problem.qd_max, problem.qdd_max)
    held = rec.status == STATUS_CODE[Status.FAILED]
    safety = safety_metrics(
        tip_err,
        rcm_err,
        held,
        rec.torque_saturated,
        rec.q,
        rec.qdot,
        rec.qdot_cmd,
        limits,
        problem.dt,
        **thresholds,
    )
    out = {
        "tip_rms_mm": _rms(tip_err),
        "tip_max_mm": float(tip_err.max()),
        "tip_final_mm": float(tip_err[-1]),
        "tip_rms_steady_mm": _rms(tip_err[steady]) if converged else None,
        "tip_max_steady_mm": float(tip_err[steady].max()) if converged else None,
        "rcm_rms_mm": _rms(rcm_err),
        "rcm_max_mm": float(rcm_err.max()),
        "rcm_rms_steady_mm": _rms(rcm_err[steady]) if converged else None,
        "rcm_max_steady_mm": float(rcm_err[steady].max()) if converged else None,
        "mu_mean": mu_mean,
        "mu_min": float(mu.min()) if mu.size else None,
        "mu_gain_pct": mu_gain_pct(mu_mean, mu_baseline),
        "convergence_time_s": float(rec.t[start]) if converged else None,
        **_named(
            "solve_us",
            ("median", "p95", "p99", "max"),
            percentiles(rec.solve_us, (50, 95, 99, 100)),
        ),
        **_named("tick_us", ("median", "p99"), percentiles(rec.tick_us, (50, 99))),
        "failures": len(failures),
        "first_failure": f"{failures[0][1]} (t = {failures[0][0]:.3f} s)" if failures else None,
        **safety,
    }
    return json_ready(out)


def tip_error_mm(rec: _Series) -> np.ndarray:
    """``|E_end| = |tip - X_d|`` per tick, in mm."""
    return 1e3 * np.linalg.norm(rec.tip - rec.X_d, axis=1)


def rcm_error_mm(rec: _Series, problem: Problem) -> np.ndarray:
    """``|E_rcm|`` of (2) at the measured wrist and tip, per tick, in mm.

    :func:`qpbench.model.kinematics.rcm_cross` over d.
    """
    return (
        1e3
        * np.linalg.norm(rcm_cross(problem.rcm, rec.wrist, rec.tip, xp=np), axis=1)
        / problem.kinematics.d
    )


def convergence_index(*within: np.ndarray) -> int | None:
    """First tick after which every mask stays true; None if the last tick fails one."""
    ok = np.logical_and.reduce(within)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return 0
    return None if bad[-1] == ok.size - 1 else int(bad[-1]) + 1


def finite_mean(x: np.ndarray) -> float | None:
    """Mean of the finite entries of ``x`` (``mu_mean``); None if there are none."""
    finite = x[np.isfinite(x)]
    return float(finite.mean()) if finite.size else None


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _named(
    prefix: str, names: tuple[str, ...], values: list[float | None]
) -> dict[str, float | None]:
    return {f"{prefix}_{name}": value for name, value in zip(names, values)}
