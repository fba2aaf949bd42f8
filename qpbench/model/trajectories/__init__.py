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

The types live in :mod:`.periodic` and :mod:`.piecewise` on :mod:`.base`;
this package names them (:data:`TRAJECTORIES`) and builds one from a scenario table
(:func:`make_trajectory`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from qpbench.model.schema import Key, ScenarioError, check_value
from qpbench.model.trajectories.base import Context, LimitCheck, Trajectory
from qpbench.model.trajectories.periodic import Circle, Sinusoid
from qpbench.model.trajectories.piecewise import MinJerk, PiecewisePolynomial, Waypoints

__all__ = [
    "TRAJECTORIES", "Circle", "Context", "LimitCheck", "MinJerk", "PiecewisePolynomial",
    "Sinusoid", "Trajectory", "Waypoints", "all_keys", "make_trajectory",
]  # fmt: skip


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
