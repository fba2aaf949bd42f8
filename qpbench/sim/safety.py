"""Safety metrics of a closed-loop run, and the warnings a user must see.

Whose fault is told apart.  The **command** (the controller's: the applied
``qdot_cmd``) is checked against the joint limits with the tight absolute
tolerance :data:`COMMAND_TOLERANCE` (a solver's rounding); the **measured**
state (the plant's: MuJoCo's q and qdot) against the same limits with a
tolerance relative to each limit, ``[safety] measured_limit_pct`` (default
1 %), since a dynamic plant tracks a command at a limit with a small
overshoot of its own (8e-4 rad/s, 0.04 %, on a fast circle).

A run is *safe* (``safe``) when the shaft never left the trocar by more than
``[safety] rcm_mm`` (default 1 mm) beyond the formulation's RCM tolerance
(``[trocar] radius`` for ``vfi``, 0 otherwise: :func:`rcm_threshold`), no
command broke a joint's velocity or position limit, and no tick was held
because the backend failed.  These are
the controller's faults.  The plant's state beyond a limit by more than the
relative tolerance, the tip beyond ``[safety] tip_mm`` (default 5 mm, the
paper's bound) and commanded accelerations beyond the robot's acceleration
limits are warned about but do not make a run unsafe (the reasons:
``docs/harness.md``, "Safety keys").
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from qpbench.common.verdicts import UNSAFE

#: Default thresholds of ``[safety]``: RCM and tip error (mm), measured state beyond a limit
#: (% of the limit).
DEFAULT_RCM_MM, DEFAULT_TIP_MM, DEFAULT_MEASURED_LIMIT_PCT = 1.0, 5.0, 1.0
#: How far (mm) a run's RCM error may exceed its start's before the approach counts as having
#: pushed the shaft off the trocar (the sweep report's "RCM grew", ``docs/sweep.md``).
RCM_GROWTH_MM = 0.5
#: A command beyond a velocity (rad/s) or position (rad) limit by more than this is a violation:
#: a solver's rounding at an active bound (1e-13 with DAQP) is not.  For the acceleration it is
#: this over dt.
COMMAND_TOLERANCE = 1e-6
#: Safety keys of a run's summary, stable and documented in ``docs/harness.md``.
SAFETY_KEYS = (
    "safe", "rcm_breach_s", "rcm_breach_first_s", "tip_breach_s", "tip_breach_first_s",
    "held_ticks", "held_first_s",
    "command_violations", "command_violation_first_s", "command_excess_max",
    "measured_violations", "measured_violation_first_s", "measured_excess_max",
    "measured_excess_pct",
    "limit_violations", "limit_violation_max", "limit_violation_first_s",
    "torque_saturated_ticks",
    "accel_max", "accel_max_ratio", "accel_violations", "accel_violation_first_s",
    "rcm_safety_mm", "rcm_radius_mm", "tip_safety_mm", "measured_limit_pct",
)  # fmt: skip


@dataclass(frozen=True)
class JointLimits:
    """The joint limits a run is checked against, one entry per joint.

    ``q_min``, ``q_max`` (rad), ``qd_max`` (rad/s) and ``qdd_max`` (rad/s^2,
    infinite where the robot has no acceleration limit).
    """

    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray


class Notice(NamedTuple):
    """One line a user must read about a run, and whether it is why the run is unsafe."""

    text: str
    unsafe: bool


def rcm_threshold(rcm_mm: float, radius_mm: float = 0.0) -> float:
    """The RCM error (mm) above which a run breaches the trocar: ``rcm_mm`` beyond the tolerance r.

    ``radius_mm`` is the formulation's own tolerance r (``Problem.rcm_radius``):
    0 where the RCM is an equality (the controller aims at the shaft through the
    trocar), ``[trocar] radius`` for ``vfi``, which keeps ``|E_rcm| <= r`` by
    design.  Either way a run is blamed only for an error beyond what its
    controller aims at by more than ``[safety] rcm_mm`` (the plant's tracking
    error and the solver's rounding within it).
    """
    return rcm_mm + radius_mm


def breach(error: np.ndarray, threshold: float, dt: float) -> tuple[float, float | None]:
    """Time (s) with ``error`` above ``threshold`` (``dt`` per tick) and the first such time
    (None if never)."""
    above = np.flatnonzero(error > threshold)
    return float(above.size * dt), (float(above[0] * dt) if above.size else None)


def first_time(mask: np.ndarray, dt: float) -> float | None:
    """Time (s) of the first true entry of ``mask``, None if there is none."""
    hits = np.flatnonzero(mask)
    return float(hits[0] * dt) if hits.size else None


def command_steps(qdot_cmd: np.ndarray) -> np.ndarray:
    """``|qdot_cmd[k] - qdot_cmd[k-1]|`` per tick and joint (rad/s), from rest at tick 0."""
    previous = np.vstack([np.zeros((1, qdot_cmd.shape[1])), qdot_cmd[:-1]])
    return np.abs(qdot_cmd - previous)


def command_acceleration(qdot_cmd: np.ndarray, dt: float) -> np.ndarray:
    """Largest commanded joint acceleration per tick (rad/s^2),
    ``max_j |qdot_cmd[k] - qdot_cmd[k-1]| / dt``.

    The backward difference of the command, the quantity the acceleration
    bounds of ``docs/problem.md`` limit (``|qdot - qdot_prev| <= qdd_max dt``).
    The run starts at rest: the first tick is measured from a zero command.
    """
    return command_steps(qdot_cmd).max(axis=1) / dt


def command_excess(
    q: np.ndarray, qdot_cmd: np.ndarray, limits: JointLimits, dt: float
) -> np.ndarray:
    """Worst excess per tick of the command over a joint limit (rad/s or rad; negative: within).

    Velocity: ``|qdot_cmd| - qd_max``.  Position: the commanded motion of the
    period from the measured state, ``q_next = q + dt qdot_cmd`` (what a
    kinematic plant reaches), beyond the limit *and* beyond where the joint
    already is, ``q_next - max(q, q_max)`` and ``min(q, q_min) - q_next``: a
    command that takes a joint across its limit, or further out of a limit
    the plant overshot, is the controller's; a joint the plant carried
    beyond a limit is not blamed on a command that brings it back.
    """
    over_qd = np.abs(qdot_cmd) - limits.qd_max
    q_next = q + dt * qdot_cmd
    beyond_max = q_next - np.maximum(q, limits.q_max)
    beyond_min = np.minimum(q, limits.q_min) - q_next
    return np.maximum.reduce([over_qd, beyond_max, beyond_min]).max(axis=1)


def measured_excess(
    q: np.ndarray, qdot: np.ndarray, limits: JointLimits
) -> tuple[np.ndarray, np.ndarray]:
    """Worst excess per tick of the measured state over a joint limit, absolute and relative.

    Returns ``(absolute, relative)``: ``absolute`` in rad or rad/s
    (``max(q_min - q, q - q_max, |qdot| - qd_max)`` over the joints), and
    ``relative`` the same excesses over the limit's own scale (``qd_max`` for
    a speed, the joint's range ``q_max - q_min`` for an angle, since an angle
    limit may be near zero), the quantity ``measured_limit_pct`` bounds.
    """
    over_q = np.maximum(limits.q_min - q, q - limits.q_max)
    over_qd = np.abs(qdot) - limits.qd_max
    absolute = np.maximum(over_q, over_qd).max(axis=1)
    scaled = np.maximum(over_q / (limits.q_max - limits.q_min), over_qd / limits.qd_max)
    relative = scaled.max(axis=1)
    return absolute, relative


def safety_metrics(
    tip_err: np.ndarray,
    rcm_err: np.ndarray,
    held: np.ndarray,
    torque_saturated: np.ndarray,
    q: np.ndarray,
    qdot: np.ndarray,
    qdot_cmd: np.ndarray,
    limits: JointLimits,
    dt: float,
    rcm_mm: float = DEFAULT_RCM_MM,
    tip_mm: float = DEFAULT_TIP_MM,
    measured_limit_pct: float = DEFAULT_MEASURED_LIMIT_PCT,
    rcm_radius_mm: float = 0.0,
) -> dict[str, Any]:
    """The :data:`SAFETY_KEYS` of a run from its per-tick series.

    Parameters
    ----------
    tip_err, rcm_err
        |E_end| and |E_rcm| per tick (mm).
    held
        True where the tick was held because the backend failed (its zero command is the
        harness's).
    torque_saturated
        True where a joint torque was clipped at its effort limit (dynamic plant).
    q, qdot
        The measured state per tick (ticks x nq; rad, rad/s).
    qdot_cmd
        The applied commands (ticks x nq, rad/s).
    limits
        The joint limits.
    dt
        Control period (s).
    rcm_mm, tip_mm, measured_limit_pct
        The thresholds of ``[safety]``.
    rcm_radius_mm
        The formulation's RCM tolerance r (mm; 0 but for ``vfi``): the RCM breaches above
        :func:`rcm_threshold`, ``rcm_mm + rcm_radius_mm``, the key ``rcm_safety_mm``.
    """
    rcm_limit = rcm_threshold(rcm_mm, rcm_radius_mm)
    rcm_s, rcm_first = breach(rcm_err, rcm_limit, dt)
    tip_s, tip_first = breach(tip_err, tip_mm, dt)
    held_ticks = int(np.count_nonzero(held))
    command = command_excess(q, qdot_cmd, limits, dt)
    command_bad = command > COMMAND_TOLERANCE
    measured, relative = measured_excess(q, qdot, limits)
    measured_bad = relative > measured_limit_pct / 100.0
    return {
        "rcm_safety_mm": float(rcm_limit),
        "rcm_radius_mm": float(rcm_radius_mm),
        "tip_safety_mm": float(tip_mm),
        "measured_limit_pct": float(measured_limit_pct),
        "safe": bool(rcm_s == 0.0 and held_ticks == 0 and not command_bad.any()),
        "rcm_breach_s": rcm_s,
        "rcm_breach_first_s": rcm_first,
        "tip_breach_s": tip_s,
        "tip_breach_first_s": tip_first,
        "held_ticks": held_ticks,
        "held_first_s": first_time(held, dt),
        **_counted("command_violation", command_bad, dt),
        "command_excess_max": float(max(command.max(), 0.0)),
        **_counted("measured_violation", measured_bad, dt),
        "measured_excess_max": float(max(measured.max(), 0.0)),
        "measured_excess_pct": float(max(100.0 * relative.max(), 0.0)),
        **_counted("limit_violation", command_bad | measured_bad, dt),
        "limit_violation_max": float(max(command.max(), measured.max(), 0.0)),
        "torque_saturated_ticks": int(np.count_nonzero(torque_saturated)),
        **acceleration_metrics(qdot_cmd, held, limits, dt),
    }


def acceleration_metrics(
    qdot_cmd: np.ndarray, held: np.ndarray, limits: JointLimits, dt: float
) -> dict[str, Any]:
    """The ``accel_*`` keys of a run: ``accel_max``, ``accel_max_ratio``, ``accel_violations``
    and ``accel_violation_first_s``.

    Over the ticks that were not held (a hold's stop is the harness's,
    counted in ``held_ticks``); the tick after a hold is measured from its
    zero command, as the acceleration bounds are.  A violation is a step
    ``|qdot_cmd[k] - qdot_cmd[k-1]|`` beyond ``qdd_max dt`` by more than
    :data:`COMMAND_TOLERANCE` (rad/s: the bound is solved at the velocity
    level).  ``accel_max_ratio`` is None where the robot has no limit.
    """
    steps = np.where(held[:, None], 0.0, command_steps(qdot_cmd))
    bad = np.asarray((steps - limits.qdd_max * dt > COMMAND_TOLERANCE).any(axis=1))
    limited = np.isfinite(limits.qdd_max).any()
    return {
        "accel_max": float(steps.max() / dt),
        "accel_max_ratio": float((steps / (limits.qdd_max * dt)).max()) if limited else None,
        **_counted("accel_violation", bad, dt),
    }


def _counted(name: str, mask: np.ndarray, dt: float) -> dict[str, Any]:
    """``{name}s`` (the ticks of ``mask``) and ``{name}_first_s`` (the first one's t)."""
    return {f"{name}s": int(np.count_nonzero(mask)), f"{name}_first_s": first_time(mask, dt)}


def warnings_of(summary: dict[str, Any]) -> list[Notice]:
    """What a user must read about one run: a line per breach, with its size, when it first
    happened and whether it makes the run unsafe (:class:`Notice`).

    Empty for a quiet run.  A crashed run (``error``) is reported by its
    caller.  Keys a summary lacks (one written before them) give no line.
    """
    if summary.get("error"):
        return []
    return _unsafe_lines(summary) + _other_lines(summary)


def warning_label(backend: str, notice: Notice) -> str:
    """``BACKEND UNSAFE`` for a notice that makes the run unsafe, else ``BACKEND``: the one
    vocabulary of the terminal and the report (:mod:`qpbench.common.verdicts`)."""
    return f"{backend} {UNSAFE}" if notice.unsafe else backend


def _unsafe_lines(s: dict[str, Any]) -> list[Notice]:
    """The breaches that make a run unsafe: RCM, held ticks, commands beyond a joint limit."""
    lines = []
    if s.get("rcm_breach_s"):
        lines.append(_error_breach(s, "RCM", "rcm", DEFAULT_RCM_MM))
    if s.get("held_ticks"):
        lines.append(
            f"{_ticks(s['held_ticks'])} held (backend failed){_since(s, 'held_first_s')}: "
            f"{failure_reason(s.get('first_failure'))}".rstrip(": ")
        )
    if s.get("command_violations"):
        lines.append(
            f"{_ticks(s['command_violations'])} with a command beyond a joint limit"
            f"{_since(s, 'command_violation_first_s')} (worst excess "
            f"{s['command_excess_max']:.3g} rad/s or rad): the controller's"
        )
    elif s.get("limit_violations") and "command_violations" not in s:  # written before the split
        lines.append(
            f"{_ticks(s['limit_violations'])} beyond a joint limit"
            f"{_since(s, 'limit_violation_first_s')} "
            f"(worst excess {s.get('limit_violation_max', 0.0):.3g} rad/s or rad; "
            "the measured state, in a summary written before the command and the plant were "
            "told apart)"
        )
    return [Notice(line, True) for line in lines]


def _other_lines(s: dict[str, Any]) -> list[Notice]:
    """The warnings that do not make a run unsafe: the plant beyond a limit, the tip lagging,
    commanded accelerations beyond the robot's limits, steps whose reported status the harness's
    check refutes."""
    lines = []
    if s.get("measured_violations"):
        lines.append(
            f"measured joint state beyond a limit by more than {s['measured_limit_pct']:g} % on "
            f"{_ticks(s['measured_violations'])}{_since(s, 'measured_violation_first_s')} (worst "
            f"{s['measured_excess_pct']:.3g} %, {s['measured_excess_max']:.3g} rad/s or rad): "
            f"{_measured_cause(s)}; the run is not unsafe for it"
        )
    if s.get("tip_breach_s"):
        lines.append(
            _error_breach(s, "tip", "tip", DEFAULT_TIP_MM)
            + ": the tip lags, the run is not unsafe for it"
        )
    if s.get("accel_violations"):
        lines.append(
            f"commanded acceleration above the robot's limit on {_ticks(s['accel_violations'])}"
            f"{_since(s, 'accel_violation_first_s')} (max {s['accel_max']:.3g} rad/s^2, "
            f"{_ratio(s['accel_max_ratio'])} its joint's limit): the controller's, the run is not "
            "unsafe for it"
        )
    if s.get("unverified_steps"):
        lines.append(_unverified_line(s))
    return [Notice(line, False) for line in lines]


def _unverified_line(s: dict[str, Any]) -> str:
    """The steps reported solved that the harness's own residual refutes (``unverified_steps``)."""
    return (
        f"{_ticks(s['unverified_steps'])} reported solved violate the QP's own constraints by "
        f"more than the backend's tolerance {s['check_tolerance']:g}"
        f"{_since(s, 'unverified_first_s')} (worst primal residual "
        f"{s['solved_residual_max']:.3g}): its status is not to be trusted; the run is not "
        "unsafe for it"
    )


def _error_breach(s: dict[str, Any], what: str, key: str, default_mm: float) -> str:
    """``WHAT error above T mm for S s from t = F s (max M mm)`` of the ``KEY_*`` keys."""
    return (
        f"{what} error above {s.get(f'{key}_safety_mm', default_mm):g} mm for "
        f"{s[f'{key}_breach_s']:.3f} s{_since(s, f'{key}_breach_first_s')} "
        f"(max {s[f'{key}_max_mm']:.3g} mm)"
    )


#: The time a summary's ``first_failure`` ends with (``"REASON (t = 0.850 s)"``).
FAILURE_TIME = re.compile(r" \(t = [^()]*\)$")


def failure_reason(first_failure: str | None) -> str:
    """``first_failure`` without the time it ends with: the warning gives that time once."""
    return FAILURE_TIME.sub("", first_failure or "")


def _ticks(n: int) -> str:
    """``1 tick``, ``N ticks``."""
    return f"{n} tick" if n == 1 else f"{n} ticks"


def _since(s: dict[str, Any], key: str) -> str:
    """`` from t = T s`` with the time of ``key``, or nothing where the summary has none."""
    return f" from t = {s[key]:.3f} s" if s.get(key) is not None else ""


def _measured_cause(s: dict[str, Any]) -> str:
    """Whose a measured state beyond a limit is, from what the run's commands did (per run, not
    per tick)."""
    if s.get("command_violations"):
        return "the plant followed commands beyond the limits"
    if s.get("accel_violations") or s.get("held_ticks"):
        return (
            "the commands within the velocity and position limits, with steps beyond the "
            "acceleration limits or held ticks"
        )
    return "the plant's overshoot, the commands within every limit"


def _ratio(ratio: float | None) -> str:
    """``19.6x``, or the excess where it is small (``1 + 3e-06x``: a solver's accuracy)."""
    if ratio is None:
        return "beyond"
    return f"{ratio:.3g}x" if ratio >= 1.01 else f"1 + {ratio - 1:.1g} times"
