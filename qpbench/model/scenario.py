"""Scenario files: the robot, trocar, desired tip trajectory and weights of (22).

A scenario is a TOML file in ``problems/`` (see ``docs/scenarios.md``).  It
is validated against :data:`SCHEMA` when loaded: an unknown key, a wrong
type or a non-positive gain raises :class:`ScenarioError` naming the file
and the key.  Geometric checks that need the robot (trocar between wrist and
tip, q0 inside the limits) are made by :func:`qpbench.model.loading.load_problem`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from qpbench.model import trajectories
from qpbench.model.catalog import FORMULATIONS, FORMULATIONS_OF_22
from qpbench.model.schema import Key, ScenarioError, check_value

__all__ = [
    "FORMULATIONS",
    "FORMULATIONS_OF_22",
    "SCHEMA",
    "TOLERANCE_FORMS",
    "Key",
    "ScenarioError",
    "read_scenario",
    "validate",
]

#: Formulations with psi eliminated through (J_T J_T^T)^-1 (17): undefined where mu is singular.
CONDENSED_FORMS = ("condensed", "soft", "hierarchy", "vfi")
#: Formulations whose RCM is a tolerance, an inequality row (``[trocar] radius``): backends that
#: solve equality tasks only refuse them (:meth:`qpbench.backends.base.Backend.reset`).
TOLERANCE_FORMS = ("vfi",)
#: Relative tolerance of "physics_dt divides dt" (:func:`physics_steps`).
RATIO_TOL = 1e-9
#: Default ``[trocar] radius`` (m): the RCM tolerance r of formulation ``vfi``.
DEFAULT_TROCAR_RADIUS = 1e-3
#: Default ``[trocar] eta`` (1/s): the gain of ``vfi``'s vector-field inequality, Table I's k2.
DEFAULT_VFI_ETA = 5.0
#: Default ``[trocar] centering``: no pull of ``vfi``'s shaft to the trocar point inside r.
DEFAULT_VFI_CENTERING = 0.0
#: Default weight of the tip slack of formulation ``soft`` against h1 = 10 (1e9 starts to fail
#: numerically).
DEFAULT_TIP_WEIGHT = 1e7
#: Formulations whose joint box has the acceleration bounds unless ``[limits] acceleration_bounds``
#: says otherwise.
ACCELERATION_BOUNDED = ("soft", "vfi")


SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("str"),
        "description": Key("str", default=""),
        "robot": Key(
            "str", required=True, help="a shipped robot name (qpbench.model.robots) or a path"
        ),
        "formulation": Key("str", default="projected", choices=FORMULATIONS),
        "duration": Key("positive", required=True),
        "dt": Key("positive", required=True),
        "q0": Key("vec", required=True, help="one angle per joint (rad)"),
    },
    "trocar": {
        "insertion": Key("positive"),
        "point": Key("vec3"),
        "radius": Key(
            "positive",
            default=DEFAULT_TROCAR_RADIUS,
            help="m, the RCM tolerance r of formulation vfi (D = |E_rcm|^2 <= r^2)",
        ),
        "eta": Key(
            "positive",
            default=DEFAULT_VFI_ETA,
            help="1/s, the gain of vfi's vector-field inequality dD/dt <= -eta (D - r^2)",
        ),
        "centering": Key(
            "nonnegative",
            default=DEFAULT_VFI_CENTERING,
            help="weight w_c of vfi's pull to the trocar point, w_c/2 |N^T (J_rcm qdot - v_rcm)|^2",
        ),
    },
    # each type's own keys are checked by qpbench.model.trajectories
    "trajectory": trajectories.all_keys(),
    "weights": {
        "h0": Key("nonnegative", required=True),
        "h1": Key("positive", required=True),
        "h2": Key("positive", required=True),
        "h3": Key("nonnegative", required=True),
        "h4": Key("positive", required=True),
        "k1": Key("positive", required=True),
        "k2": Key("positive", required=True),
        "alpha": Key("positive", required=True),
        "w_tip": Key(
            "positive",
            default=DEFAULT_TIP_WEIGHT,
            help="weight of the tip slack of formulation soft",
        ),
    },
    "limits": {
        "acceleration": Key(
            "vec",
            help="joint acceleration limits (rad/s^2), one per joint; default: the robot data's",
        ),
        "acceleration_bounds": Key(
            "bool",
            help="bound |qdot - qdot_prev| by acceleration * dt; default: on for soft and vfi",
        ),
    },
    "safety": {
        "rcm_mm": Key(
            "positive", default=1.0, help="RCM error (mm) above which a run breaches the trocar"
        ),
        "tip_mm": Key(
            "positive",
            default=5.0,
            help="tip error (mm) above which a run breaches the tracking bound",
        ),
        "measured_limit_pct": Key(
            "nonnegative",
            default=1.0,
            help="% of a joint's limit (its range for an angle) by which the "
            "measured state may exceed it before it counts",
        ),
    },
    "initial": {
        "tip_offset": Key("vec3", default=[0.0, 0.0, 0.0]),
        "rcm_offset": Key("vec3", default=[0.0, 0.0, 0.0]),
        "random_q0": Key("bool", default=False),
        "random_q0_spread": Key("nonnegative", default=0.05),
        "random_pose": Key("bool", default=False),
        "self_motion_spread": Key("nonnegative", default=0.5),
        "insertion_min": Key("positive"),
        "insertion_max": Key("positive"),
        "limit_margin": Key("nonnegative", default=0.05),
        "random_tip_offset": Key("nonnegative", default=0.0),
        "random_rcm_offset": Key("nonnegative", default=0.0),
    },
    "frames": {
        "wrist": Key("str"),
        "flange": Key("str"),
        "tip": Key("str"),
    },
    "controller": {
        "kp": Key("vec", help="joint stiffness (Nm/rad), one per joint; default: the robot data's"),
        "kd": Key("vec", help="joint damping (Nm s/rad), one per joint; default: the robot data's"),
        "physics_dt": Key("positive", default=0.0005),
    },
    # Plant effects (qpbench.model.effects): no defaults here, so that an absent section stays
    # empty.
    "disturbance": {
        "body": Key("str", help="the body the force acts on (default tool_tip)"),
        "step_force": Key("vec3", help="N, base frame (default 0)"),
        "step_start": Key("nonnegative", help="s (default 0)"),
        "step_end": Key("positive", help="s (default: the end of the run)"),
        "sine_amplitude": Key("vec3", help="N, base frame (default 0)"),
        "sine_frequency": Key("positive", help="Hz; required with a nonzero sine_amplitude"),
        "sine_start": Key("nonnegative", help="s (default 0)"),
    },
    "sensor": {
        "noise_std": Key("nonnegative", help="rad, Gaussian per joint (default 0)"),
        "quantization": Key("nonnegative", help="rad, resolution of the reading (default 0: none)"),
        "seed": Key(
            "nonnegative_int", help="the noise stream, default 0 (not combined with the run's seed)"
        ),
    },
    "model_error": {
        "tool_mass": Key(
            "nonnegative", help="kg added to the tool tip body of the simulated robot"
        ),
        "friction": Key("joints", help="Nm, Coulomb joint friction (MuJoCo frictionloss)"),
        "damping": Key("joints", help="Nm s/rad, viscous joint damping (MuJoCo damping)"),
    },
}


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
                sections[section][name] = check_value(key, sections[section][name], where)
            elif key.required:
                raise ScenarioError(f"{where}: missing required key")
            elif key.default is not None:
                sections[section][name] = key.default
    return sections


def read_scenario(path: Path) -> dict[str, dict[str, Any]]:
    """Parse and validate a scenario file; every problem raises :class:`ScenarioError`."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: a folder, not a scenario file (.toml)") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    sections = validate(raw, str(path))
    trocar = sections["trocar"]
    if ("insertion" in trocar) == ("point" in trocar):
        raise ScenarioError(f"{path}: [trocar]: give exactly one of 'insertion' or 'point'")
    try:
        physics_steps(sections[""]["dt"], sections["controller"]["physics_dt"])
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return sections


def physics_steps(dt: float, physics_dt: float) -> int:
    """Physics steps per control period; ``physics_dt`` must be <= 1 ms and divide ``dt``."""
    if not 0.0 < physics_dt <= 1e-3:
        raise ValueError(f"[controller] physics_dt must be in (0, 1 ms], got {physics_dt:g} s")
    steps = round(dt / physics_dt)
    if steps < 1 or abs(steps * physics_dt - dt) > RATIO_TOL * dt:
        raise ValueError(
            f"[controller] physics_dt = {physics_dt:g} s must divide the control period dt = "
            f"{dt:g} s into an integer number of physics steps"
        )
    return steps
