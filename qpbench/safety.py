"""Safety metrics of a closed-loop run, and the warnings a user must see.

A run is *safe* (``safe``) when the shaft never left the trocar by more than
``[safety] rcm_mm`` (default 1 mm), no measured joint angle or velocity
exceeded its limit, and no tick was held because the backend failed.  The
tip bound ``[safety] tip_mm`` (default 5 mm, the paper's bound) is scored
(``tip_breach_s``) but does not make a run unsafe: a tip that lags an
impossible target is graceful degradation, a shaft that leaves the trocar is
not.  Keys and definitions: ``docs/harness.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Default thresholds (mm) of ``[safety]``.
DEFAULT_RCM_MM, DEFAULT_TIP_MM = 1.0, 5.0
#: Safety keys of a run's summary, stable and documented in ``docs/harness.md``.
SAFETY_KEYS = (
    "safe", "rcm_breach_s", "rcm_breach_first_s", "tip_breach_s", "tip_breach_first_s", "held_ticks",
    "held_first_s", "limit_violation_first_s", "torque_saturated_ticks", "accel_max", "rcm_safety_mm", "tip_safety_mm",
)  # fmt: skip


def breach(error: np.ndarray, threshold: float, dt: float) -> tuple[float, float | None]:
    """Time (s) with ``error`` above ``threshold`` (``dt`` per tick) and the first such time (None if never)."""
    above = np.flatnonzero(error > threshold)
    return float(above.size * dt), (float(above[0] * dt) if above.size else None)


def first_time(mask: np.ndarray, dt: float) -> float | None:
    """Time (s) of the first true entry of ``mask``, None if there is none."""
    hits = np.flatnonzero(mask)
    return float(hits[0] * dt) if hits.size else None


def command_acceleration(qdot_cmd: np.ndarray, dt: float) -> np.ndarray:
    """Largest commanded joint acceleration per tick, ``max_j |qdot_cmd[k] - qdot_cmd[k-1]| / dt`` (rad/s^2).

    The run starts at rest: the first tick is measured from a zero command.
    """
    previous = np.vstack([np.zeros((1, qdot_cmd.shape[1])), qdot_cmd[:-1]])
    return np.abs(qdot_cmd - previous).max(axis=1) / dt


def safety_metrics(tip_err: np.ndarray, rcm_err: np.ndarray, held: np.ndarray, violations: np.ndarray,
                   torque_saturated: np.ndarray, qdot_cmd: np.ndarray, dt: float,
                   rcm_mm: float = DEFAULT_RCM_MM, tip_mm: float = DEFAULT_TIP_MM) -> dict[str, Any]:
    """The :data:`SAFETY_KEYS` of a run from its per-tick series.

    Parameters
    ----------
    tip_err, rcm_err
        |E_end| and |E_rcm| per tick (mm).
    held
        True where the tick was held because the backend failed.
    violations
        True where a measured joint angle or velocity was beyond its limit (``qpbench.harness.limit_excess``
        above ``LIMIT_TOLERANCE``).
    torque_saturated
        True where a joint torque was clipped at its effort limit (dynamic plant).
    qdot_cmd
        The applied commands (ticks x nq, rad/s).
    dt
        Control period (s).
    rcm_mm, tip_mm
        The thresholds of ``[safety]``.
    """
    rcm_s, rcm_first = breach(rcm_err, rcm_mm, dt)
    tip_s, tip_first = breach(tip_err, tip_mm, dt)
    held_ticks = int(np.count_nonzero(held))
    return {
        "rcm_safety_mm": float(rcm_mm),
        "tip_safety_mm": float(tip_mm),
        "safe": bool(rcm_s == 0.0 and held_ticks == 0 and not violations.any()),
        "rcm_breach_s": rcm_s,
        "rcm_breach_first_s": rcm_first,
        "tip_breach_s": tip_s,
        "tip_breach_first_s": tip_first,
        "held_ticks": held_ticks,
        "held_first_s": first_time(held, dt),
        "limit_violation_first_s": first_time(violations, dt),
        "torque_saturated_ticks": int(np.count_nonzero(torque_saturated)),
        "accel_max": float(command_acceleration(qdot_cmd, dt).max()),
    }


def warnings_of(summary: dict[str, Any]) -> list[str]:
    """What a user must read about one run: a line per breach, with its size and when it first happened.

    Empty for a safe run.  A crashed run (``error``) is reported by its caller.
    """
    if summary.get("error") or "safe" not in summary:
        return []
    rcm_mm = summary.get("rcm_safety_mm", DEFAULT_RCM_MM)
    lines = []
    if summary.get("rcm_breach_s"):
        lines.append(f"RCM error above {rcm_mm:g} mm for {summary['rcm_breach_s']:.3f} s from t = "
                     f"{summary['rcm_breach_first_s']:.3f} s (max {summary['rcm_max_mm']:.3g} mm)")
    if summary.get("held_ticks"):
        lines.append(f"{summary['held_ticks']} ticks held (backend failed) from t = {summary['held_first_s']:.3f} s: "
                     f"{summary.get('first_failure') or ''}".rstrip(": "))
    if summary.get("limit_violations"):
        lines.append(f"{summary['limit_violations']} ticks beyond a joint limit from t = "
                     f"{summary['limit_violation_first_s']:.3f} s (worst {summary['limit_violation_max']:.3g})")
    return lines
