"""The building blocks of file validation: a key's kind, and the one error every bad input raises.

Scenario files (:mod:`qpbench.model.scenario`), trajectory specifications
(:mod:`qpbench.model.trajectories`) and robot data (:mod:`qpbench.model.robots`) are
checked key by key with :class:`Key` and :func:`check_value`; every problem is
a :class:`ScenarioError` whose message names the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class Key:
    """One allowed key: its kind, whether it is required, and its default.

    Kinds: ``float``, ``positive``, ``nonnegative``, ``int``, ``nonnegative_int``, ``str``,
    ``bool``,
    ``vec3`` (3 finite numbers), ``vec`` (a list of finite numbers, its length
    checked where it is known, e.g. one per joint), ``table`` (a list of
    3-vectors, checked by its user), ``joints`` (a non-negative number for
    every joint, or a list of them, one per joint, its length checked by its user).
    """

    kind: str
    required: bool = False
    default: Any = None
    choices: tuple[str, ...] = ()
    help: str = ""


def check_value(key: Key, value: Any, where: str) -> Any:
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
    if key.kind in ("vec3", "vec"):
        return _vector(value, 3 if key.kind == "vec3" else None, where)
    if key.kind == "joints":
        if isinstance(value, list):
            values = _vector(value, None, where)
            if any(v < 0 for v in values):
                raise ScenarioError(f"{where}: every entry must be non-negative, got {value!r}")
            return values
        return check_value(Key("nonnegative"), value, where)
    if key.kind == "table":
        if not isinstance(value, list) or not value:
            raise ScenarioError(
                f"{where}: expected a non-empty list of [x, y, z] points, got {value!r}"
            )
        return [_vector(row, 3, f"{where}[{i}]") for i, row in enumerate(value)]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    if key.kind in ("int", "nonnegative_int"):
        if value != int(value):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
        if key.kind == "nonnegative_int" and value < 0:
            raise ScenarioError(f"{where}: must be non-negative, got {value!r}")
        return int(value)
    if key.kind == "positive" and value <= 0:
        raise ScenarioError(f"{where}: must be positive, got {value!r}")
    if key.kind == "nonnegative" and value < 0:
        raise ScenarioError(f"{where}: must be non-negative, got {value!r}")
    return float(value)


def _vector(value: Any, size: int | None, where: str) -> list[float]:
    numbers = isinstance(value, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    )
    if not numbers or (size is not None and len(value) != size) or not value:
        expected = (
            f"a list of {size} numbers" if size is not None else "a non-empty list of numbers"
        )
        raise ScenarioError(f"{where}: expected {expected}, got {value!r}")
    if not all(math.isfinite(v) for v in value):
        raise ScenarioError(f"{where}: every entry must be finite, got {value!r}")
    return [float(v) for v in value]
