"""The layout of a result folder, what the experiments write and the report reads.

Every experiment of :mod:`qpbench.experiments.runner` writes the same layout::

    DIR/config.json                      what the folder holds results of (kind, scenario, formulation, ...)
    DIR/environment.json                 the machine (:mod:`qpbench.experiments.environment`)
    DIR/runs/<backend>/<seed>.json       one record per finished run, with its ``config`` (resume reads these)
    DIR/series/<backend>/<seed>.csv.gz   a run's time series (gzip CSV, fast level 1), one row per stored tick
    DIR/.qpbench.lock                    the lock of the process writing the folder (``runner.FolderLock``)

and the report adds ``summary.{csv,json,md}`` (a comparison), ``sweep.csv``
and ``report.md`` (a sweep), the figures and ``report.html``.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.common.files import file_stem, write_atomic

#: gzip level of the series files: level 1 writes a 10000-tick series about 14x faster than 9, 10 % larger.
SERIES_GZIP_LEVEL = 1


def decimate(series: dict[str, np.ndarray], every: int) -> dict[str, np.ndarray]:
    """Every ``every``-th tick of each series (the summary is always computed on all ticks)."""
    return {name: np.asarray(values)[::every] for name, values in series.items()}


def record_path(out: Path, backend: str, seed: int = 0) -> Path:
    """Where the record of ``backend``'s run from ``seed`` is kept in a result folder."""
    return Path(out) / "runs" / file_stem(backend) / f"{int(seed)}.json"


def read_record(out: Path, backend: str, seed: int = 0) -> dict[str, Any] | None:
    """The record of ``backend``'s run from ``seed``; None if there is none (or it is not JSON)."""
    try:
        return json.loads(record_path(out, backend, seed).read_text())
    except (OSError, ValueError):
        return None


def series_path(out: Path, backend: str, seed: int = 0) -> Path:
    """Where the time series of ``backend``'s run from ``seed`` is stored in a result folder."""
    return Path(out) / "series" / file_stem(backend) / f"{int(seed)}.csv.gz"


def write_series(out: Path, backend: str, series: dict[str, np.ndarray], seed: int = 0) -> None:
    """The series as gzip-compressed CSV, atomically (``mtime=0``: same bytes for the same data)."""
    data = gzip.compress(series_to_csv(series).encode(), compresslevel=SERIES_GZIP_LEVEL, mtime=0)
    write_atomic(series_path(out, backend, seed), data)


def read_series(path: Path) -> dict[str, np.ndarray]:
    """A series written by :func:`write_series` (or a plain ``.csv``).

    All-numeric files are parsed by ``np.loadtxt`` (C speed); a file with a
    text column goes through the ``csv`` module, column by column.
    """
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt", newline="") as handle:
        text = handle.read()
    header = next(csv.reader([text.partition("\n")[0]]))
    try:
        table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2, comments=None)
    except ValueError:
        return _parse_series(list(csv.reader(io.StringIO(text, newline=""))))
    return {key: table[:, index] for key, index in _column_groups(header).items()}


def series_to_csv(series: dict[str, np.ndarray]) -> str:
    """One row per tick; a 2-D series ``q`` becomes columns ``q_1 .. q_7``; 10 significant digits.

    Numbers are written as ``f"{float(v):.10g}"`` would (``%.10g``, one
    format operation per row when every column is numeric), text as it is.
    """
    columns: dict[str, np.ndarray] = {}
    for name, values in series.items():
        values = np.asarray(values)
        if values.ndim == 1:
            columns[name] = values
        else:
            for j in range(values.shape[1]):
                columns[f"{name}_{j + 1}"] = values[:, j]
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(columns)
    if all(values.dtype.kind in "biuf" for values in columns.values()):
        line = ",".join(["%.10g"] * len(columns)) + writer.dialect.lineterminator
        table = np.column_stack(list(columns.values())).astype(float) if columns else np.zeros((0, 0))
        buffer.write("".join([line % row for row in map(tuple, table.tolist())]))
        return buffer.getvalue()
    for row in zip(*columns.values()):
        writer.writerow([v if isinstance(v, str) else f"{float(v):.10g}" for v in row])
    return buffer.getvalue()


def _column_groups(header: list[str]) -> dict[str, int | list[int]]:
    """Series name -> its column (a 1-D series) or columns (``q_1 .. q_7``, a 2-D series)."""
    grouped: dict[str, list[int]] = {}
    for index, name in enumerate(header):
        base, _, suffix = name.rpartition("_")
        key = base if suffix.isdigit() and base else name
        grouped.setdefault(key, []).append(index)
    return {key: indices[0] if len(indices) == 1 and key in header else indices for key, indices in grouped.items()}


def _parse_series(rows: list[list[str]]) -> dict[str, np.ndarray]:
    """Inverse of :func:`series_to_csv` for any columns: float where a series parses, else text."""
    header, body = rows[0], rows[1:]
    series: dict[str, np.ndarray] = {}
    for key, index in _column_groups(header).items():
        indices = [index] if isinstance(index, int) else index
        raw = [[row[i] for i in indices] for row in body]
        try:
            values = np.array(raw, dtype=float)
        except ValueError:
            values = np.array(raw, dtype=object)
        series[key] = values[:, 0] if isinstance(index, int) else values
    return series


def load_records(out: Path) -> list[dict[str, Any]]:
    """Every record in ``out/runs`` (any configuration), by ``order`` then backend then seed."""
    records = [json.loads(p.read_text()) for p in sorted(Path(out).glob("runs/*/*.json"))]
    return sorted(records, key=lambda r: (r.get("order", 0), r.get("backend", ""), r.get("seed", 0)))
