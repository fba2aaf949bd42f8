"""The metrics of a closed-loop run, from its per-tick series.

``docs/harness.md`` defines every key.

:func:`metrics` turns the series that :func:`qpbench.sim.harness.simulate`
recorded into the summary: tip and RCM errors (|E_end|, |E_rcm| of (2)),
manipulability (5) and its gain over the h0 = 0 run, convergence time,
solve and tick latencies (the first tick's apart from the warm ones), the
ticks that missed their deadline, the steps reported solved that the
harness's own check refutes (:mod:`qpbench.sim.checks`), and the safety keys
(:mod:`qpbench.sim.safety`).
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
from qpbench.sim.safety import SAFETY_KEYS, JointLimits, first_time, rcm_threshold, safety_metrics

if TYPE_CHECKING:
    from qpbench.sim.series import Series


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
    "solve_first_us",
    "tick_first_us",
    "solve_warm_us_median",
    "solve_warm_us_p99",
    "deadline_misses",
    "deadline_miss_pct",
    "deadline_miss_run_max",
)
#: Keys of the harness's independent check of the steps (:mod:`qpbench.sim.checks`).
CHECK_KEYS = (
    "unverified_steps",
    "unverified_first_s",
    "solved_residual_max",
    "unchecked_steps",
    "check_tolerance",
)


#: The metric keys of ``RunResult.summary``, stable and documented in ``docs/harness.md``.
METRIC_KEYS = (
    "tip_rms_mm", "tip_max_mm", "tip_final_mm", "tip_rms_steady_mm", "tip_max_steady_mm",
    "rcm_rms_mm", "rcm_max_mm", "rcm_rms_steady_mm", "rcm_max_steady_mm",
    "mu_mean", "mu_min", "mu_gain_pct", "convergence_time_s",
    *TIMING_KEYS, "deadline_us", *CHECK_KEYS,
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
    rec: Series,
    problem: Problem,
    failures: list[tuple[float, str]],
    tip_threshold_mm: float = 1.0,
    rcm_threshold_mm: float = 1.0,
    mu_baseline: float | None = None,
    deadline_us: float | None = None,
    tolerance: float | None = None,
) -> dict[str, Any]:
    """The summary metrics of a recorded run (definitions in ``docs/harness.md``).

    The RCM thresholds (``rcm_threshold_mm`` of the convergence time, ``[safety] rcm_mm``) count
    beyond the formulation's tolerance ``problem.rcm_radius`` (:func:`rcm_threshold`).
    ``deadline_us`` is the budget of a tick (the control period by default);
    ``tolerance`` the backend's stated accuracy that a solved step's residual
    is checked against (None: the check keys are null, as for a replay).
    """
    tip_err, rcm_err = tip_error_mm(rec), rcm_error_mm(rec, problem)
    radius_mm = 1e3 * problem.rcm_radius
    start = convergence_index(
        tip_err < tip_threshold_mm, rcm_err < rcm_threshold(rcm_threshold_mm, radius_mm)
    )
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
        rcm_radius_mm=radius_mm,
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
        **cold_warm_metrics(rec.solve_us, rec.tick_us),
        **deadline_metrics(rec.tick_us, problem.dt * 1e6 if deadline_us is None else deadline_us),
        **check_metrics(rec.primal_residual, rec.status, tolerance, problem.dt),
        "failures": len(failures),
        "first_failure": f"{failures[0][1]} (t = {failures[0][0]:.3f} s)" if failures else None,
        **safety,
    }
    return json_ready(out)


def cold_warm_metrics(solve_us: np.ndarray, tick_us: np.ndarray) -> dict[str, float | None]:
    """The first tick apart from the warm ones (the first solve, the warm percentiles).

    ``solve_first_us``, ``tick_first_us``, ``solve_warm_us_median`` and
    ``solve_warm_us_p99``.  Tick 0 is the backend's first after ``reset``: its setup (a
    persistent solver's factorization, a compiled tick's first DAQP setup) is in it; the
    warm percentiles are over ticks 1 to n - 1 (held ones left out, as for ``solve_us_*``).
    """
    first, tick = float(solve_us[0]), float(tick_us[0])
    warm = percentiles(solve_us[1:], (50, 99))
    return {
        "solve_first_us": first if np.isfinite(first) else None,
        "tick_first_us": tick if np.isfinite(tick) else None,
        **_named("solve_warm_us", ("median", "p99"), warm),
    }


def deadline_metrics(tick_us: np.ndarray, deadline_us: float) -> dict[str, Any]:
    """``deadline_us``, and the ticks whose ``tick_us`` exceeds it.

    ``deadline_misses``, ``deadline_miss_pct`` (of all ticks) and ``deadline_miss_run_max``
    (the longest run of consecutive misses); null where no tick was timed (a replay).
    """
    if not np.isfinite(tick_us).any():
        counts = ("deadline_misses", "deadline_miss_pct", "deadline_miss_run_max")
        return {"deadline_us": float(deadline_us), **dict.fromkeys(counts)}
    missed = tick_us > deadline_us
    count = int(np.count_nonzero(missed))
    return {
        "deadline_us": float(deadline_us),
        "deadline_misses": count,
        "deadline_miss_pct": 100.0 * count / missed.size,
        "deadline_miss_run_max": longest_run(missed),
    }


def longest_run(mask: np.ndarray) -> int:
    """The largest number of consecutive true entries of ``mask`` (0 if none is)."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((stops - starts).max()) if starts.size else 0


def check_metrics(
    residual: np.ndarray, status: np.ndarray, tolerance: float | None, dt: float
) -> dict[str, Any]:
    """The :data:`CHECK_KEYS`: the steps reported solved against the harness's own residual.

    ``unverified_steps`` (and the first one's t): solved steps whose primal residual
    (:func:`qpbench.sim.checks.primal_residual`) exceeds ``tolerance``;
    ``solved_residual_max`` the largest residual of a solved step; ``unchecked_steps`` solved
    steps the harness could not check (the backend kept no instance).  All null without a
    ``tolerance``.
    """
    if tolerance is None:
        return dict.fromkeys(CHECK_KEYS)
    solved = status == STATUS_CODE[Status.SOLVED]
    checked = solved & np.isfinite(residual)
    bad = checked & (residual > tolerance)
    return {
        "unverified_steps": int(np.count_nonzero(bad)),
        "unverified_first_s": first_time(bad, dt),
        "solved_residual_max": float(residual[checked].max()) if checked.any() else None,
        "unchecked_steps": int(np.count_nonzero(solved & ~checked)),
        "check_tolerance": float(tolerance),
    }


def tip_error_mm(rec: Series) -> np.ndarray:
    """``|E_end| = |tip - X_d|`` per tick, in mm."""
    return 1e3 * np.linalg.norm(rec.tip - rec.X_d, axis=1)


def rcm_error_mm(rec: Series, problem: Problem) -> np.ndarray:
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
