"""Piecewise-polynomial trajectories: ``waypoints`` (spline or minimum jerk) and ``min_jerk``."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from scipy.interpolate import CubicSpline

from qpbench.model.schema import Key, ScenarioError

from qpbench.model.trajectories.base import Context, Trajectory


@dataclass(frozen=True)
class PiecewisePolynomial(Trajectory):
    """``X_d(t) = center + sum_j C[i, j] (t - b_i)^j`` on ``[b_i, b_{i+1}]``.

    Held before b_0 and after b_N.

    ``breaks`` (N + 1, increasing, s) and ``coefficients`` (N, degree + 1, 3;
    m, ascending powers).  The base of ``waypoints`` and ``min_jerk``.
    """

    breaks: np.ndarray = field(default_factory=lambda: np.zeros(2))
    coefficients: np.ndarray = field(default_factory=lambda: np.zeros((1, 1, 3)))

    def parameters(self) -> np.ndarray:
        """``[center; breaks; coefficients]`` (coefficients C-ordered)."""
        return np.concatenate([self.center, self.breaks, self.coefficients.ravel()]).astype(float)

    def structure(self) -> tuple:
        return (self.kind, *self.coefficients.shape[:2])

    @staticmethod
    def expression(t: ca.SX, p: ca.SX, structure: tuple) -> tuple[ca.SX, ca.SX]:
        """One polynomial per segment, selected by the clamped time.

        Zero velocity outside [b_0, b_N].
        """
        _, segments, order = structure
        center, breaks = p[0:3], p[3 : 4 + segments]
        C = p[4 + segments :]
        clamped = ca.fmin(ca.fmax(t, breaks[0]), breaks[segments])
        X, V = ca.SX.zeros(3), ca.SX.zeros(3)
        for i in range(segments):
            last = i == segments - 1
            inside = (clamped >= breaks[i]) * (
                clamped <= breaks[i + 1] if last else clamped < breaks[i + 1]
            )
            tau = clamped - breaks[i]
            rows = [C[(i * order + j) * 3 : (i * order + j) * 3 + 3] for j in range(order)]
            position, velocity = rows[-1], ca.SX.zeros(3)
            for j in range(order - 2, -1, -1):  # Horner, with the derivative alongside
                velocity = velocity * tau + position
                position = position * tau + rows[j]
            X += inside * position
            V += inside * velocity
        moving = (t > breaks[0]) * (t < breaks[segments])
        return center + X, moving * V

    def check(self, context: Context, key: str, samples_per_segment: int = 50) -> None:
        """Raise unless the tip's speed and acceleration along the path are within limits.

        The robot's limits.
        """
        if context.check_limits is None:
            return
        times = np.concatenate(
            [
                np.linspace(a, b, samples_per_segment, endpoint=False)
                for a, b in zip(self.breaks[:-1], self.breaks[1:])
            ]
        )
        context.check_limits(times, *self.derivatives(times), context.where(key))


#: Minimum-jerk profile s(τ) = 10 τ³ - 15 τ⁴ + 6 τ⁵ (Flash and Hogan 1985), ascending powers.
MIN_JERK = np.array([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])


def min_jerk_segments(times: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Coefficients (N, 6, 3) of minimum-jerk moves between consecutive ``points``.

    At ``times``, at rest at each.
    """
    durations = np.diff(times)
    scale = durations[:, None] ** -np.arange(6)  # s(τ / T) in powers of τ
    return (MIN_JERK * scale)[:, :, None] * np.diff(points, axis=0)[:, None, :] + np.pad(
        points[:-1, None, :], ((0, 0), (0, 5), (0, 0))
    )


def spline_segments(times: np.ndarray, points: np.ndarray, rest: bool) -> np.ndarray:
    """Coefficients (N, 4, 3) of the C2 cubic spline through ``points``.

    Clamped at rest, or not-a-knot.
    """
    spline = CubicSpline(times, points, axis=0, bc_type="clamped" if rest else "not-a-knot")
    return spline.c[::-1].transpose(1, 0, 2)  # scipy: (4, N, 3) in descending powers


def read_waypoints(path: Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and points (m) of a waypoint CSV with header ``t,x,y,z``.

    Strictly increasing times.
    """
    try:
        rows = list(csv.reader(path.read_text().splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{where}: cannot read {path} ({exc})") from None
    if not rows or [c.strip() for c in rows[0]] != ["t", "x", "y", "z"]:
        raise ScenarioError(f"{where}: {path} must start with the header t,x,y,z")
    try:
        table = np.array([[float(c) for c in row] for row in rows[1:] if row], dtype=float)
    except ValueError as exc:
        raise ScenarioError(f"{where}: {path}: not a number ({exc})") from None
    if table.ndim != 2 or table.shape[1] != 4 or len(table) < 2:
        raise ScenarioError(f"{where}: {path} needs at least 2 rows of 4 numbers")
    if not np.isfinite(table).all():
        raise ScenarioError(f"{where}: {path}: every entry must be finite")
    t = table[:, 0]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if t[0] < 0 or bad.size:
        row = 2 if t[0] < 0 else int(bad[0]) + 3
        raise ScenarioError(
            f"{where}: {path} line {row}: times must be non-negative and strictly increasing"
        )
    return t, table[:, 1:]


@dataclass(frozen=True)
class Waypoints(PiecewisePolynomial):
    """A CSV path ``t,x,y,z``: offsets from the tip at q0, or base-frame points.

    Offsets with ``relative = true``.

    ``interpolation = "spline"`` (C2 cubic, at rest at both ends unless
    ``rest = false``) or ``"min_jerk"`` (one minimum-jerk move per row, at
    rest at every waypoint).  Checked at load: the header, monotone times,
    and (unless ``check_limits = false``) the tip's speed and acceleration
    against the robot's joint limits.
    """

    kind: ClassVar[str] = "waypoints"
    keys: ClassVar[dict[str, Key]] = {
        "file": Key("str", required=True),
        "relative": Key("bool", default=True),
        "interpolation": Key("str", default="spline", choices=("spline", "min_jerk")),
        "rest": Key("bool", default=True),
        "check_limits": Key("bool", default=True),
        "center": Key("vec3"),
    }

    @classmethod
    def from_spec(cls, spec: dict[str, Any], context: Context) -> "Waypoints":
        path = Path(spec["file"])
        path = path if path.is_absolute() else context.source.parent / path
        times, points = read_waypoints(path, context.where("file"))
        center = (
            np.array(spec.get("center", context.start_tip), float)
            if spec["relative"]
            else np.zeros(3)
        )
        if spec["interpolation"] == "min_jerk":
            coefficients = min_jerk_segments(times, points)
        else:
            coefficients = spline_segments(times, points, spec["rest"])
        trajectory = cls(center=center, breaks=times, coefficients=coefficients)
        if spec["check_limits"]:
            trajectory.check(context, "file")
        return trajectory


@dataclass(frozen=True)
class MinJerk(PiecewisePolynomial):
    """Point-to-point moves from the tip at q0: to ``points[i]`` (offsets, m) in ``durations[i]`` s.

    Each move is a minimum-jerk profile, at rest at every point; ``start``
    seconds of rest come first.  Checked at load like :class:`Waypoints`.
    """

    kind: ClassVar[str] = "min_jerk"
    keys: ClassVar[dict[str, Key]] = {
        "points": Key("table", required=True),
        "durations": Key("vec", required=True),
        "start": Key("nonnegative", default=0.0),
        "check_limits": Key("bool", default=True),
        "center": Key("vec3"),
    }

    @classmethod
    def from_spec(cls, spec: dict[str, Any], context: Context) -> "MinJerk":
        points, durations = np.array(spec["points"]), np.array(spec["durations"])
        if durations.shape != (len(points),) or np.any(durations <= 0):
            raise ScenarioError(
                f"{context.where('durations')}: expected {len(points)} positive durations, one per "
                "point"
            )
        times = spec["start"] + np.concatenate([[0.0], np.cumsum(durations)])
        path = np.vstack([np.zeros(3), points])
        center = np.array(spec.get("center", context.start_tip), float)
        trajectory = cls(center=center, breaks=times, coefficients=min_jerk_segments(times, path))
        if spec["check_limits"]:
            trajectory.check(context, "points")
        return trajectory
