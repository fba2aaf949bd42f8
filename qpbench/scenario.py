"""Scenario files: the robot, trocar, desired tip trajectory and weights of (22).

A scenario is a TOML file in ``problems/`` (see ``docs/scenarios.md``).  It
is validated against :data:`SCHEMA` when loaded: an unknown key, a wrong
type or a non-positive gain raises :class:`ScenarioError` naming the file
and the key.  Geometric checks that need the robot (trocar between wrist and
tip, q0 inside the limits) are made by :func:`qpbench.problem.load_problem`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMULATIONS = ("paper", "projected", "condensed")


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class Key:
    """One allowed key: its kind, whether it is required, and its default."""

    kind: str  # "float", "positive", "nonnegative", "vec3", "vec7", "str", "int", "bool"
    required: bool = False
    default: Any = None
    choices: tuple[str, ...] = ()


SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("str"),
        "description": Key("str", default=""),
        "robot": Key("str", required=True),
        "formulation": Key("str", default="projected", choices=FORMULATIONS),
        "duration": Key("positive", required=True),
        "dt": Key("positive", required=True),
        "q0": Key("vec7", required=True),
    },
    "trocar": {
        "insertion": Key("positive"),
        "point": Key("vec3"),
    },
    "trajectory": {
        "type": Key("str", required=True, choices=("sinusoid", "circle")),
        "center": Key("vec3"),
        "amplitude": Key("vec3"),
        "frequency": Key("nonnegative"),
        "phase": Key("vec3"),
        "radius": Key("positive"),
        "normal": Key("vec3"),
    },
    "weights": {
        "h0": Key("nonnegative", required=True),
        "h1": Key("positive", required=True),
        "h2": Key("positive", required=True),
        "h3": Key("nonnegative", required=True),
        "h4": Key("positive", required=True),
        "k1": Key("positive", required=True),
        "k2": Key("positive", required=True),
        "alpha": Key("positive", required=True),
    },
    "initial": {
        "tip_offset": Key("vec3", default=[0.0, 0.0, 0.0]),
        "rcm_offset": Key("vec3", default=[0.0, 0.0, 0.0]),
        "random_q0": Key("bool", default=False),
        "random_q0_spread": Key("nonnegative", default=0.05),
    },
    "controller": {
        "kp": Key("vec7", default=[80.0, 120.0, 60.0, 30.0, 20.0, 10.0, 10.0]),
        "kd": Key("vec7", default=[6.0, 10.0, 5.0, 3.0, 2.0, 1.0, 1.0]),
        "physics_dt": Key("positive", default=0.0005),
    },
}


def _check_value(key: Key, value: Any, where: str) -> Any:
    """Return ``value`` converted to the key's kind, or raise naming ``where``."""
    if key.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {value!r}")
        if key.choices and value not in key.choices:
            raise ScenarioError(f"{where}: {value!r} is not one of {', '.join(key.choices)}")
        return value
    if key.kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: expected true or false, got {value!r}")
        return value
    if key.kind in ("vec3", "vec7"):
        size = int(key.kind[3:])
        if (
            not isinstance(value, list)
            or len(value) != size
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        ):
            raise ScenarioError(f"{where}: expected a list of {size} numbers, got {value!r}")
        if not all(math.isfinite(v) for v in value):
            raise ScenarioError(f"{where}: every entry must be finite, got {value!r}")
        return [float(v) for v in value]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    if key.kind == "positive" and value <= 0:
        raise ScenarioError(f"{where}: must be positive, got {value!r}")
    if key.kind == "nonnegative" and value < 0:
        raise ScenarioError(f"{where}: must be non-negative, got {value!r}")
    return float(value)


def validate(raw: dict[str, Any], source: str) -> dict[str, dict[str, Any]]:
    """Check ``raw`` (a parsed TOML document) against :data:`SCHEMA`.

    Returns the sections with every default filled in; the top-level keys are
    under ``""``.  Raises :class:`ScenarioError` naming ``source`` and the key.
    """
    sections: dict[str, dict[str, Any]] = {name: {} for name in SCHEMA}
    for name, value in raw.items():
        if name in SCHEMA and name != "":
            if not isinstance(value, dict):
                raise ScenarioError(f"{source}: [{name}] must be a table")
            sections[name] = dict(value)
        elif name in SCHEMA[""]:
            sections[""][name] = value
        else:
            raise ScenarioError(f"{source}: unknown key {name!r}")
    for section, keys in SCHEMA.items():
        label = f"[{section}] " if section else ""
        for name in sections[section]:
            if name not in keys:
                raise ScenarioError(f"{source}: unknown key {label}{name!r}")
        for name, key in keys.items():
            where = f"{source}: {label}{name}"
            if name in sections[section]:
                sections[section][name] = _check_value(key, sections[section][name], where)
            elif key.required:
                raise ScenarioError(f"{where}: missing required key")
            elif key.default is not None:
                sections[section][name] = key.default
    return sections


@dataclass(frozen=True)
class Trajectory:
    """Desired tip trajectory X_d(t) and its derivative (used in (20)).

    ``sinusoid``: ``X_d = c + a * sin(2 pi f t + phase)`` per axis;
    ``circle``: ``X_d = c + r (cos(2 pi f t) e1 + sin(2 pi f t) e2) - r e1``,
    a circle through ``c`` in the plane normal to ``normal``.
    """

    kind: str
    center: np.ndarray
    frequency: float
    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 0.0
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(X_d(t), dX_d/dt(t))`` in metres and metres per second."""
        w = 2 * math.pi * self.frequency
        if self.kind == "sinusoid":
            angle = w * t + self.phase
            return self.center + self.amplitude * np.sin(angle), self.amplitude * w * np.cos(angle)
        e1, e2 = _plane_basis(self.normal)
        c, s = math.cos(w * t), math.sin(w * t)
        X = self.center + self.radius * ((c - 1.0) * e1 + s * e2)
        return X, self.radius * w * (-s * e1 + c * e2)

    def coefficients(self) -> np.ndarray:
        """``[c; u; v; w]`` with ``X_d(t) = c + u sin(w t) + v cos(w t)``, this trajectory in closed form.

        The compiled problem (:func:`qpbench.qp.desired_trajectory`) evaluates
        X_d(t) from these: ``a sin(w t + phase) = a cos(phase) sin(w t) + a sin(phase) cos(w t)``
        for the sinusoid, ``c - r e1 + r e2 sin(w t) + r e1 cos(w t)`` for the circle.
        """
        w = 2 * math.pi * self.frequency
        if self.kind == "sinusoid":
            c, u, v = self.center, self.amplitude * np.cos(self.phase), self.amplitude * np.sin(self.phase)
        else:
            e1, e2 = _plane_basis(self.normal)
            c, u, v = self.center - self.radius * e1, self.radius * e2, self.radius * e1
        return np.concatenate([c, u, v, [w]]).astype(float)


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def make_trajectory(spec: dict[str, Any], start_tip: np.ndarray, source: str) -> Trajectory:
    """Build the :class:`Trajectory` of a validated ``[trajectory]`` table.

    ``center`` defaults to the tip position at q0 (``start_tip``).
    """
    kind = spec["type"]
    center = np.array(spec.get("center", start_tip), dtype=float)
    need: dict[str, tuple[str, ...]] = {"sinusoid": ("amplitude", "frequency"), "circle": ("radius", "frequency")}
    for name in need[kind]:
        if name not in spec:
            raise ScenarioError(f"{source}: [trajectory] {name}: required for type {kind!r}")
    if kind == "circle" and "normal" in spec and np.linalg.norm(spec["normal"]) == 0:
        raise ScenarioError(f"{source}: [trajectory] normal: must be a non-zero vector")
    return Trajectory(
        kind=kind,
        center=center,
        frequency=spec["frequency"],
        amplitude=np.array(spec.get("amplitude", [0.0] * 3)),
        phase=np.array(spec.get("phase", [0.0] * 3)),
        radius=spec.get("radius", 0.0),
        normal=np.array(spec.get("normal", [0.0, 0.0, 1.0])),
    )


def read_scenario(path: Path) -> dict[str, dict[str, Any]]:
    """Parse and validate a scenario file; every problem raises :class:`ScenarioError`."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    sections = validate(raw, str(path))
    trocar = sections["trocar"]
    if ("insertion" in trocar) == ("point" in trocar):
        raise ScenarioError(f"{path}: [trocar]: give exactly one of 'insertion' or 'point'")
    return sections


