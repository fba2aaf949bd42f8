"""Periodic trajectories: ``sinusoid`` and ``circle``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from qpbench.model.schema import Key, ScenarioError

from qpbench.model.trajectories.base import Context, Trajectory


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
