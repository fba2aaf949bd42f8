"""Desired tool-tip trajectories X_d(t) of (20), one class per type.

Every trajectory is a frozen dataclass with a ``center`` (the origin its
shape is drawn from; the tip position at q0 unless the scenario says
otherwise) and:

- :meth:`Trajectory.parameters`: its numbers, a vector that goes into the
  compiled problem's ``params`` (:mod:`qpbench.model.qp`);
- :meth:`Trajectory.expression`: X_d(t) and dX_d/dt as a CasADi expression
  of ``t`` and those parameters, compiled into the graph of (22);
- :meth:`Trajectory.structure`: what the expression depends on besides the
  parameters (e.g. the number of segments), so that two trajectories with
  the same structure share one compiled graph.

The numbers the metrics use (``__call__``, :meth:`Trajectory.sample`) are
the same expression evaluated by CasADi: the controller and the metrics see
one X_d, bit for bit.  Types (``[trajectory] type`` in a scenario):

``sinusoid``
    ``X_d = c + a sin(2 pi f t + phase)`` per axis.
``circle``
    a circle of radius r through c, in the plane normal to ``normal``.
``waypoints``
    a CSV file ``t,x,y,z`` (s, m), interpolated by a C2 cubic spline or by
    minimum-jerk segments; at rest at both ends unless ``rest = false``.
``min_jerk``
    point-to-point moves, each a minimum-jerk profile, at rest at every point.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar

import casadi as ca
import numpy as np
from scipy.interpolate import CubicSpline

from qpbench.model.schema import Key, ScenarioError, check_value

#: A load-time check of a sampled tip motion: ``(times, velocities, accelerations, where)``, raises
#: ScenarioError.
LimitCheck = Callable[[np.ndarray, np.ndarray, np.ndarray, str], None]


@dataclass(frozen=True)
class Context:
    """What building a trajectory from a scenario may need.

    ``start_tip``: the tip position at q0 (m); ``source``: the scenario file
    (named in errors); ``check_limits``: the robot's check of a sampled tip
    motion against its joint limits (:func:`qpbench.model.loading.tip_motion_check`).
    """

    start_tip: np.ndarray
    source: Path
    check_limits: LimitCheck | None = None

    def where(self, key: str) -> str:
        """``file: [trajectory] key``, the prefix of an error about ``key``."""
        return f"{self.source}: [trajectory] {key}"


@dataclass(frozen=True)
class Trajectory:
    """Base class: X_d(t) = the CasADi :meth:`expression` of t and :meth:`parameters`."""

    center: np.ndarray
    #: The ``[trajectory] type`` of this class.
    kind: ClassVar[str] = ""
    #: Scenario keys of this type (besides ``type``), validated with
    #: :func:`qpbench.model.schema.check_value`.
    keys: ClassVar[dict[str, Key]] = {}

    def parameters(self) -> np.ndarray:  # pragma: no cover - abstract
        """The numbers of the trajectory, as fed to :meth:`expression`."""
        raise NotImplementedError

    def structure(self) -> tuple:
        """What :meth:`expression` depends on besides the parameters.

        Equal structures share a graph.
        """
        return (self.kind, self.parameters().size)

    @staticmethod
    def expression(
        t: ca.SX, p: ca.SX, structure: tuple
    ) -> tuple[ca.SX, ca.SX]:  # pragma: no cover - abstract
        """X_d(t) and dX_d/dt (3 each) of the parameters ``p``.

        For a trajectory of ``structure``.
        """
        raise NotImplementedError

    @classmethod
    def from_spec(
        cls, spec: dict[str, Any], context: Context
    ) -> "Trajectory":  # pragma: no cover - abstract
        """The trajectory of a validated ``[trajectory]`` table."""
        raise NotImplementedError

    def shifted(self, offset: np.ndarray) -> "Trajectory":
        """The same trajectory moved by ``offset`` (m)."""
        return replace(self, center=np.asarray(self.center, float) + offset)

    @cached_property
    def function(self) -> ca.Function:
        """``(t, p) -> (X_d, dX_d/dt)``, the expression as a CasADi function."""
        t, p = ca.SX.sym("t"), ca.SX.sym("p", self.parameters().size)
        return ca.Function(
            f"trajectory_{self.kind}", [t, p], list(self.expression(t, p, self.structure()))
        )

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(X_d(t), dX_d/dt(t))`` in metres and metres per second."""
        X, V = self.function(t, self.parameters())
        return np.array(X).ravel(), np.array(V).ravel()

    def derivatives(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dX_d/dt and d2X_d/dt2 (n x 3 each) at ``times``.

        The expression and its derivative in t.
        """
        t, p = ca.SX.sym("t"), ca.SX.sym("p", self.parameters().size)
        _, V = self.expression(t, p, self.structure())
        motion = ca.Function("motion", [t, p], [V, ca.jacobian(V, t)]).map(len(times))
        V, A = motion(np.reshape(times, (1, -1)), self.parameters())
        return np.array(V).T, np.array(A).T

    def sample(self, times: np.ndarray) -> np.ndarray:
        """X_d at every entry of ``times`` (n x 3), the same numbers as :meth:`__call__`."""
        times = np.asarray(times, dtype=float)
        if times.size == 0:
            return np.zeros((0, 3))
        X, _ = self.function.map(times.size)(times.reshape(1, -1), self.parameters())
        return np.array(X).T


def harmonic(t: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``X = c + u sin(w t) + v cos(w t)`` and its derivative, ``p = [c; u; v; w]``.

    For the sinusoid and the circle.
    """
    c, u, v, w = p[0:3], p[3:6], p[6:9], p[9]
    s, k = ca.sin(w * t), ca.cos(w * t)
    return c + u * s + v * k, w * (u * k - v * s)


@dataclass(frozen=True)
class Sinusoid(Trajectory):
    """``X_d = c + a sin(2 pi f t + phase)`` per axis, written ``c + u sin(w t) + v cos(w t)``."""

    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frequency: float = 0.0
    phase: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kind: ClassVar[str] = "sinusoid"
    keys: ClassVar[dict[str, Key]] = {
        "center": Key("vec3"),
        "amplitude": Key("vec3", required=True),
        "frequency": Key("nonnegative", required=True),
        "phase": Key("vec3", default=[0.0, 0.0, 0.0]),
    }

    def parameters(self) -> np.ndarray:
        """``[c; u; v; w]`` of a sine with a phase.

        ``a sin(w t + phase) = a cos(phase) sin(w t) + a sin(phase) cos(w t)``.
        """
        w = 2 * math.pi * self.frequency
        u, v = self.amplitude * np.cos(self.phase), self.amplitude * np.sin(self.phase)
        return np.concatenate([self.center, u, v, [w]]).astype(float)

    @staticmethod
    def expression(t: ca.SX, p: ca.SX, structure: tuple) -> tuple[ca.SX, ca.SX]:
        return harmonic(t, p)

    @classmethod
    def from_spec(cls, spec: dict[str, Any], context: Context) -> "Sinusoid":
        return cls(
            center=np.array(spec.get("center", context.start_tip), float),
            amplitude=np.array(spec["amplitude"]),
            frequency=spec["frequency"],
            phase=np.array(spec["phase"]),
        )


@dataclass(frozen=True)
class Circle(Trajectory):
    """A circle of ``radius`` through ``center`` (at t = 0) at ``frequency``.

    In the plane normal to ``normal``.
    """

    radius: float = 0.0
    frequency: float = 0.0
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    kind: ClassVar[str] = "circle"
    keys: ClassVar[dict[str, Key]] = {
        "center": Key("vec3"),
        "radius": Key("positive", required=True),
        "frequency": Key("nonnegative", required=True),
        "normal": Key("vec3", default=[0.0, 0.0, 1.0]),
    }

    def parameters(self) -> np.ndarray:
        """``[c - r e1; r e2; r e1; w]``: ``X = c + r ((cos(w t) - 1) e1 + sin(w t) e2)``."""
        e1, e2 = plane_basis(self.normal)
        w = 2 * math.pi * self.frequency
        return np.concatenate(
            [self.center - self.radius * e1, self.radius * e2, self.radius * e1, [w]]
        ).astype(float)

    @staticmethod
    def expression(t: ca.SX, p: ca.SX, structure: tuple) -> tuple[ca.SX, ca.SX]:
        return harmonic(t, p)

    @classmethod
    def from_spec(cls, spec: dict[str, Any], context: Context) -> "Circle":
        if np.linalg.norm(spec["normal"]) == 0:
            raise ScenarioError(f"{context.where('normal')}: must be a non-zero vector")
        return cls(
            center=np.array(spec.get("center", context.start_tip), float),
            radius=spec["radius"],
            frequency=spec["frequency"],
            normal=np.array(spec["normal"]),
        )


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An orthonormal basis ``e1, e2`` of the plane normal to ``normal``."""
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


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


#: Trajectory types by their ``[trajectory] type``.
TRAJECTORIES: dict[str, type[Trajectory]] = {
    cls.kind: cls for cls in (Sinusoid, Circle, Waypoints, MinJerk)
}


def all_keys() -> dict[str, Key]:
    """``type`` and every type's keys: the ``[trajectory]`` table of the scenario schema.

    Defaults per type.
    """
    keys = {"type": Key("str", required=True, choices=tuple(TRAJECTORIES))}
    for cls in TRAJECTORIES.values():
        keys.update(
            {name: replace(key, required=False, default=None) for name, key in cls.keys.items()}
        )
    return keys


def make_trajectory(spec: dict[str, Any], context: Context) -> Trajectory:
    """The trajectory of a ``[trajectory]`` table checked against :func:`all_keys`.

    Keys of another type are refused; the type's own keys get their
    defaults and required keys are checked, each error naming file and key.
    """
    cls = TRAJECTORIES[spec["type"]]
    for name in spec:
        if name != "type" and name not in cls.keys:
            raise ScenarioError(
                f"{context.where(name)}: not a key of type {cls.kind!r} "
                f"(its keys: {', '.join(cls.keys)})"
            )
    values = {}
    for name, key in cls.keys.items():
        if name in spec:
            values[name] = check_value(key, spec[name], context.where(name))
        elif key.required:
            raise ScenarioError(f"{context.where(name)}: required for type {cls.kind!r}")
        elif key.default is not None:
            values[name] = key.default
    return cls.from_spec(values, context)
