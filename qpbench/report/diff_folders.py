"""The result folders ``qpbench diff`` compares, read as rows of numbers and their timing noise.

:func:`read_table` turns a folder of any kind into a :class:`Table`: one row per
backend (compare), per scenario, formulation and backend (stress), per backend
over its seeds (sweep), per formulation, backend, preset and mode (bench), and
for each timing of a row the spread its own repeated measurements show
(:func:`spread`): the medians (or p99) of ten consecutive blocks of a run's
stored per-tick series, or the per-seed values of a sweep.  A bench folder
keeps one median per instance and has no noise of its own.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.common.files import read_csv
from qpbench.experiments import folders
from qpbench.experiments.catalog import folder as stress_folder

#: Blocks a stored per-tick series is cut into for its noise (:func:`block_spread`).
NOISE_BLOCKS = 10
#: Fewest finite samples a block (or a sweep's seeds) must have for its spread to count.
NOISE_MIN_SAMPLES = 3
#: A row's timing key -> (its per-tick series, the percentile of the series it is).
SERIES_OF: Mapping[str, tuple[str, float]] = {
    "solve_us_median": ("solve_us", 50.0),
    "solve_us_p99": ("solve_us", 99.0),
    "tick_us_median": ("tick_us", 50.0),
    "tick_us_p99": ("tick_us", 99.0),
}
#: Per-seed keys of ``sweep.csv`` aggregated per backend: key -> how (median over the seeds, or
#: the runs where it is positive).
SWEEP_EXTRA = {
    "solve_us_median": "median",
    "tick_us_median": "median",
    "deadline_miss_pct": "median",
    "unverified_steps": "runs",
}


@dataclass
class Table:
    """One folder as :func:`read_table` reads it.

    ``rows`` maps a row's label to its values; ``noise`` maps ``(label, key)`` of a timing to
    the ratio its folder's repeated measurements span (:func:`spread`).
    """

    kind: str
    path: Path
    config: dict[str, Any]
    rows: dict[str, dict[str, Any]]
    noise: dict[tuple[str, str], float] = field(default_factory=dict)


def folder_kind(path: Path) -> str:
    """``bench``, ``stress``, ``sweep`` or ``compare``: what ``path`` holds (ValueError if none)."""
    path = Path(path)
    for kind, marker in (
        ("bench", "aggregate.json"),
        ("stress", "stress.json"),
        ("sweep", "sweep.csv"),
        ("compare", "summary.json"),
        ("compare", "runs"),
    ):
        if (path / marker).exists():
            return kind
    raise ValueError(
        f"{path}: not a result folder (no summary.json, runs/, sweep.csv, stress.json or "
        "aggregate.json)"
    )


def read_table(path: Path) -> Table:
    """The rows and timing noise of the result folder ``path`` (:func:`folder_kind`)."""
    path = Path(path)
    kind = folder_kind(path)
    config = _json(path / "config.json") or {}
    reader = {"bench": _bench, "stress": _stress, "sweep": _sweep, "compare": _compare}[kind]
    rows, noise = reader(path)
    return Table(kind, path, config, rows, noise)


def _json(path: Path) -> Any:
    return json.loads(path.read_text()) if path.exists() else None


def _compare(path: Path) -> tuple[dict[str, dict[str, Any]], dict[tuple[str, str], float]]:
    """A compare folder: its summaries (``summary.json``, else the records of its configuration)."""
    summaries = _json(path / "summary.json")
    if summaries is None:
        config = _json(path / "config.json")
        summaries = [r for r in folders.load_records(path) if r.get("config") == config]
    rows = {s["backend"]: s for s in summaries}
    noise = {}
    for label, row in rows.items():
        noise.update(_series_noise(path, label, row, label))
    return rows, noise


def _stress(path: Path) -> tuple[dict[str, dict[str, Any]], dict[tuple[str, str], float]]:
    """A stress suite: ``stress.json``, a row per scenario, formulation and backend."""
    suite = _json(path / "stress.json") or {}
    rows, where = {}, {}
    for formulation, scenarios in suite.items():
        for scenario, backends in scenarios.items():
            for backend, summary in backends.items():
                label = f"{scenario}-{formulation} {backend}"
                rows[label] = summary
                where[label] = stress_folder(path, scenario, formulation), backend
    noise = {}
    for label, (sub, backend) in where.items():
        noise.update(_series_noise(sub, label, rows[label], backend))
    return rows, noise


def _series_noise(
    path: Path, label: str, row: Mapping[str, Any], backend: str
) -> dict[tuple[str, str], float]:
    """``(label, key) -> spread`` of each :data:`SERIES_OF` timing of ``backend``'s series.

    From its stored series in the compare folder ``path``; nothing where none is stored.
    """
    series_file = folders.series_path(path, backend, row.get("seed") or 0)
    if not series_file.exists():
        return {}
    series = folders.read_series(series_file)
    noise = {}
    for key, (name, q) in SERIES_OF.items():
        factor = block_spread(series.get(name), q)
        if factor is not None:
            noise[(label, key)] = factor
    return noise


def _sweep(path: Path) -> tuple[dict[str, dict[str, Any]], dict[tuple[str, str], float]]:
    """A sweep: its per-backend statistics and, from ``sweep.csv``, :data:`SWEEP_EXTRA`."""
    stats = {row["backend"]: dict(row) for row in _json(path / "summary.json") or []}
    seeds: dict[str, list[dict[str, Any]]] = {}
    for row in read_csv(path / "sweep.csv"):
        seeds.setdefault(row["backend"], []).append(row)
    noise = {}
    for backend, group in seeds.items():
        row = stats.setdefault(backend, {"backend": backend})
        for key, how in SWEEP_EXTRA.items():
            values = _finite(r.get(key) for r in group)
            if how == "runs":
                row[f"{key}_runs"] = int(np.count_nonzero(values > 0)) if values.size else None
                continue
            row[key] = float(np.median(values)) if values.size else None
            factor = spread(values) if key in SERIES_OF else None
            if factor is not None:
                noise[(backend, key)] = factor
    return stats, noise


def _bench(path: Path) -> tuple[dict[str, dict[str, Any]], dict[tuple[str, str], float]]:
    """A bench folder: ``aggregate.json``, a row per formulation, backend, preset and mode."""
    rows = {}
    for row in _json(path / "aggregate.json") or []:
        preset = row.get("preset", row.get("settings"))  # the key's name before 0.9
        rows[f"{row['formulation']} {row['backend']} {preset} {row['mode']}"] = row
    return rows, {}


def _finite(values: Iterable[Any]) -> np.ndarray:
    """The finite numbers among ``values`` (bools and text left out)."""
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    array = np.asarray(numbers, dtype=float)
    return array[np.isfinite(array)]


def spread(values: Sequence[float] | np.ndarray) -> float | None:
    """How far repeated measurements of one timing scatter: their 90th over their 10th percentile.

    None for fewer than :data:`NOISE_MIN_SAMPLES` positive finite values.
    """
    data = _finite(values)
    data = data[data > 0]
    if data.size < NOISE_MIN_SAMPLES:
        return None
    low, high = np.percentile(data, (10, 90))
    return float(high / low)


def block_spread(series: np.ndarray | None, q: float, blocks: int = NOISE_BLOCKS) -> float | None:
    """:func:`spread` of the ``q``-th percentiles of ``blocks`` consecutive blocks of ``series``.

    A run's per-tick times, cut into blocks of equal length, are repeated measurements of
    the same statistic under the machine's changing load; None where the series is too short
    (fewer than :data:`NOISE_MIN_SAMPLES` finite samples per block).
    """
    if series is None:
        return None
    data = _finite(np.asarray(series).ravel())
    if data.size < blocks * NOISE_MIN_SAMPLES:
        return None
    return spread([float(np.percentile(part, q)) for part in np.array_split(data, blocks)])
