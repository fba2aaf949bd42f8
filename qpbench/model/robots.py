"""Robots: a URDF with a straight tool, and the data the benchmark needs beside it.

A scenario names its robot (``robot = "lwr4"``) or gives a path.  A name is
a robot data file shipped in ``problems/robots/<name>.toml``::

    description = "KUKA LWR4+ with a 0.35 m straight tool"
    urdf = "lwr4_tool.urdf"            # relative to this file
    [frames]                           # frame names in the URDF (defaults shown)
    wrist = "wrist"
    flange = "flange"
    tip = "tool_tip"
    [limits]
    acceleration = [...]               # rad/s^2 per joint, where the maker publishes them
    [controller]                       # default joint impedance gains of the MuJoCo plant
    kp = [...]
    kd = [...]

A path is either such a data file (``.toml``) or a bare URDF (``.urdf``, the
default frame names, no acceleration limits, no default gains); a relative
path is taken from the scenario's folder.  Joint position, velocity and
torque limits always come from the URDF (``docs/robots.md``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.model.paths import problems_dir
from qpbench.model.schema import ScenarioError

#: Frame names used when neither the robot data nor the scenario names them.
DEFAULT_FRAMES = {"wrist": "wrist", "flange": "flange", "tip": "tool_tip"}
#: Keys of a robot data file, by section ("" is the top level).
ROBOT_KEYS = {
    "": ("description", "urdf", "frames", "limits", "controller"),
    "frames": tuple(DEFAULT_FRAMES),
    "limits": ("acceleration",),
    "controller": ("kp", "kd"),
}


@dataclass(frozen=True)
class Robot:
    """A robot model and its data.

    Attributes
    ----------
    name : str
        The robot's name (the data file's stem, or the URDF's).
    urdf : Path
        The URDF read by CasADi (through Pinocchio), Pinocchio and MuJoCo.
    frames : dict
        URDF frame names of the ``wrist`` (r_{m-1}, a point on the shaft
        behind the trocar), the ``flange`` (its x, y axes span the plane
        normal to the shaft) and the tool ``tip`` (r_m).
    acceleration : ndarray or None
        Joint acceleration limits (rad/s^2) published by the maker.
    controller : dict
        Default ``kp``, ``kd`` gains of the MuJoCo plant's joint controller.
    description : str
    """

    name: str
    urdf: Path
    frames: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_FRAMES))
    acceleration: np.ndarray | None = None
    controller: dict[str, list[float]] = field(default_factory=dict)
    description: str = ""


def robots_dir() -> Path:
    """Folder of the shipped robot data files and URDFs."""
    return problems_dir() / "robots"


def list_robots() -> list[str]:
    """Names of the shipped robots (their data files)."""
    return sorted(p.stem for p in robots_dir().glob("*.toml"))


def resolve_robot(spec: str, base: Path, where: str) -> Robot:
    """The robot of a scenario's ``robot`` key: a shipped name, or a path from the folder ``base``.

    Every problem raises :class:`~qpbench.model.schema.ScenarioError` naming ``where``.
    """
    path = Path(spec)
    if path.suffix in (".toml", ".urdf") or len(path.parts) > 1:
        path = path if path.is_absolute() else (base / path)
        path = path.resolve()
        if not path.exists():
            raise ScenarioError(f"{where}: no such file {path}")
        return load_robot_data(path) if path.suffix == ".toml" else Robot(name=path.stem, urdf=path)
    data = robots_dir() / f"{spec}.toml"
    if not data.exists():
        raise ScenarioError(
            f"{where}: unknown robot {spec!r}; shipped: {', '.join(list_robots())} (or give a path)"
        )
    return load_robot_data(data)


def load_robot_data(path: Path) -> Robot:
    """Read and validate a robot data file (the module docstring's format)."""
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    _check_keys(raw, path)
    if not isinstance(raw.get("urdf"), str):
        raise ScenarioError(f"{path}: urdf: required, the URDF file name relative to {path.parent}")
    urdf = (path.parent / raw["urdf"]).resolve()
    if not urdf.exists():
        raise ScenarioError(f"{path}: urdf: no such file {urdf}")
    frames = {
        **DEFAULT_FRAMES,
        **{k: _string(v, f"{path}: [frames] {k}") for k, v in raw.get("frames", {}).items()},
    }
    limits, controller = raw.get("limits", {}), raw.get("controller", {})
    acceleration = limits.get("acceleration")
    return Robot(
        name=path.stem,
        urdf=urdf,
        frames=frames,
        acceleration=None
        if acceleration is None
        else np.array(_numbers(acceleration, f"{path}: [limits] acceleration")),
        controller={k: _numbers(v, f"{path}: [controller] {k}") for k, v in controller.items()},
        description=_string(raw.get("description", ""), f"{path}: description"),
    )


def _check_keys(raw: dict[str, Any], path: Path) -> None:
    for name, value in raw.items():
        if name not in ROBOT_KEYS[""]:
            raise ScenarioError(f"{path}: unknown key {name!r}")
        if name in ROBOT_KEYS and name != "":
            if not isinstance(value, dict):
                raise ScenarioError(f"{path}: [{name}] must be a table")
            unknown = set(value) - set(ROBOT_KEYS[name])
            if unknown:
                raise ScenarioError(f"{path}: unknown key [{name}] {sorted(unknown)[0]!r}")


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected a string, got {value!r}")
    return value


def _numbers(value: Any, where: str) -> list[float]:
    ok = isinstance(value, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    )
    if not ok or not all(math.isfinite(v) for v in value):
        raise ScenarioError(f"{where}: expected a list of finite numbers, got {value!r}")
    return [float(v) for v in value]


def torque_acceleration_limit(
    urdf: Path, margin: float = 0.5, samples: int = 2000, seed: int = 0
) -> float:
    """A joint acceleration limit that the torque limits can always produce.

    In rad/s^2, the same for every joint.

    For any acceleration with ``|qdd_j| <= a`` the torque ``M(q) qdd + g(q)``
    stays within the effort limits when ``a <= (tau_max_i - |g_i(q)|) / sum_j
    |M_ij(q)|`` for every joint i.  This returns ``margin`` times the smallest
    such bound over ``samples`` uniformly drawn configurations (Pinocchio's
    CRBA and gravity; the margin leaves torque for the velocity terms and the
    impedance feedback).  It is the default of robots whose maker publishes
    no acceleration limits (``docs/robots.md``).
    """
    import pinocchio as pin  # noqa: PLC0415 - only for this derivation

    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    rng = np.random.default_rng(seed)
    worst = math.inf
    for _ in range(samples):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T  # CRBA fills the upper triangle
        g = pin.computeGeneralizedGravity(model, data, q)
        worst = min(worst, float(np.min((model.effortLimit - np.abs(g)) / np.abs(M).sum(axis=1))))
    return margin * worst
