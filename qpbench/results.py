"""Result files of ``qpbench compare``: atomic writes, summaries, time series.

Layout of a result folder::

    DIR/config.json              what was run (problem, formulation, plant, duration, seed, preset, settings)
    DIR/runs/<backend>.json      one summary per finished run, with its ``config`` (resume reads these)
    DIR/series/<backend>.csv.gz  the run's time series (gzip CSV, fast level 1), one row per stored tick
    DIR/summary.{csv,json,md}    one row per backend
    DIR/*.png                    figures (see :mod:`qpbench.plots`)
    DIR/.qpbench.lock            the lock of the process writing the folder (:class:`qpbench.compare.FolderLock`)
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

#: Columns of the comparison table: (summary key, header, format).
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("backend", "backend", "{}"),
    ("tip_rms_mm", "tip RMS [mm]", "{:.3f}"),
    ("tip_max_mm", "tip max [mm]", "{:.3f}"),
    ("rcm_rms_mm", "RCM RMS [mm]", "{:.3f}"),
    ("rcm_max_mm", "RCM max [mm]", "{:.3f}"),
    ("mu_mean", "mu mean", "{:.4f}"),
    ("mu_min", "mu min", "{:.4f}"),
    ("mu_gain_pct", "mu gain [%]", "{:+.2f}"),
    ("convergence_time_s", "conv. [s]", "{:.3f}"),
    ("solve_us_median", "solve med [us]", "{:.1f}"),
    ("solve_us_p99", "solve p99 [us]", "{:.1f}"),
    ("command_violations", "limit viol. (cmd)", "{}"),
    ("measured_violations", "limit viol. (plant)", "{}"),
    ("failures", "failures", "{}"),
    ("rcm_breach_s", "RCM breach [s]", "{:.3f}"),
    ("accel_max", "accel max [rad/s^2]", "{:.3g}"),
    ("safe", "safe", "{}"),
)
#: Cells marked where the run's summary says so: key -> (the summary key that flags it, the mark
#: appended to the cell).
FLAGGED: dict[str, tuple[str, str]] = {"accel_max": ("accel_violations", " > limit")}
#: The comparison table on a terminal, readable at 80 columns: (header, summary keys) of paired columns,
#: with units in the headers; the full table is ``summary.md`` (:data:`TABLE_COLUMNS`).
TERMINAL_COLUMNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("backend", ("backend",)),
    ("tip [mm]\nRMS/max", ("tip_rms_mm", "tip_max_mm")),
    ("RCM [mm]\nRMS/max", ("rcm_rms_mm", "rcm_max_mm")),
    ("μ gain\n[%]", ("mu_gain_pct",)),
    ("solve [µs]\nmed/p99", ("solve_us_median", "solve_us_p99")),
    ("fail/\nsafe", ("failures", "safe")),
)
#: The terminal's marks (as :data:`FLAGGED`), explained under the table by :data:`TERMINAL_NOTES`.
TERMINAL_FLAGGED: dict[str, tuple[str, str]] = {"safe": ("accel_violations", "*")}
TERMINAL_NOTES = {"accel_violations": "*: commanded acceleration above the robot's limit"}
#: gzip level of the series files: level 1 writes a 10000-tick series about 14x faster than 9, 10 % larger.
SERIES_GZIP_LEVEL = 1


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``.

    A reader never sees a half-written file, and an interrupted write leaves
    the previous version in place.  The file is readable by all (mode 644),
    like one written directly, not private as ``mkstemp`` makes it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, mode) as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def writable_folder(path: Path, target: Path | None = None) -> Path:
    """Check that folder ``path`` can be created (if need be) and written; create nothing.

    Raises ``ValueError`` naming ``target`` (a file to be written there) or
    ``path`` when a part of it is a file, or when no file can be created in
    it or, if it does not exist yet, in its nearest existing parent (tried
    with a temporary file, removed at once).  Call it before the work whose
    results go there.
    """
    path = Path(path)
    named = target or path
    for part in (path, *path.parents):
        if part.exists() or part.is_symlink():
            break
    if not part.is_dir():
        raise ValueError(f"{named}: {part} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=part):
            pass
    except OSError as exc:
        raise ValueError(f"{named}: cannot write there ({exc.strerror or type(exc).__name__})") from None
    return path


def writable_file(path: Path) -> Path:
    """Check that file ``path`` can be written (its folder by :func:`writable_folder`); ``ValueError`` otherwise."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a file")
    writable_folder(path.parent, path)
    return path


def remove_partial(folder: Path) -> list[Path]:
    """Remove the temporary files that interrupted :func:`write_atomic` calls left under ``folder``; return them.

    Only for a folder no other process is writing (a locked result folder).
    """
    leftovers = [path for path in Path(folder).rglob(".*.tmp") if path.is_file()]
    for path in leftovers:
        path.unlink(missing_ok=True)
    return leftovers


def json_ready(value: Any) -> Any:
    """Plain JSON types: numpy scalars to Python, NaN and inf to None."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, value: Any) -> None:
    """Write ``value`` as indented JSON, atomically."""
    write_atomic(path, json.dumps(json_ready(value), indent=2) + "\n")


def file_stem(backend: str) -> str:
    """A file name for a backend name (``qpsolvers:daqp`` -> ``qpsolvers-daqp``)."""
    return backend.replace(":", "-").replace("/", "-")


def decimate(series: dict[str, np.ndarray], every: int) -> dict[str, np.ndarray]:
    """Every ``every``-th tick of each series (the summary is always computed on all ticks)."""
    return {name: np.asarray(values)[::every] for name, values in series.items()}


def series_path(out: Path, backend: str) -> Path:
    """Where the time series of ``backend`` is stored in a result folder."""
    return Path(out) / "series" / f"{file_stem(backend)}.csv.gz"


def write_series(out: Path, backend: str, series: dict[str, np.ndarray]) -> None:
    """The series as gzip-compressed CSV, atomically (``mtime=0``: same bytes for the same data)."""
    data = gzip.compress(series_to_csv(series).encode(), compresslevel=SERIES_GZIP_LEVEL, mtime=0)
    write_atomic(series_path(out, backend), data)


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


def format_cell(value: Any, fmt: str) -> str:
    """A table cell: ``-`` for a missing value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(value)


def flagged(summary: dict[str, Any], key: str,
            marks: dict[str, tuple[str, str]] = FLAGGED) -> bool:
    """Whether the cell ``key`` of ``summary`` carries its mark of ``marks`` (:data:`FLAGGED`:
    ``accel_max`` above the robot's acceleration limit, ``accel_violations`` > 0; never for a
    summary without the flag's key)."""
    return key in marks and bool(summary.get(marks[key][0]))


def table_cell(summary: dict[str, Any], key: str, fmt: str) -> str:
    """A cell of :data:`TABLE_COLUMNS`: :func:`format_cell`, and its :data:`FLAGGED` mark."""
    text = format_cell(summary.get(key), fmt)
    return text + FLAGGED[key][1] if flagged(summary, key) else text


def terminal_cell(key: str, value: Any) -> str:
    """A cell of :data:`TERMINAL_COLUMNS`: as few characters as the value needs at its precision."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if key.endswith("_mm"):
        return f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}" if abs(value) < 1000 else f"{value:.0f}"
    if key.startswith("solve_us"):
        return f"{value:.1f}" if abs(value) < 100 else f"{value:.0f}"
    if key == "mu_mean":
        return f"{value:.4f}"
    if key == "mu_gain_pct":
        return f"{value:+.2f}"
    if key == "safe":
        return "ok" if value else "NO"
    return str(value)


def terminal_rows(summaries: Iterable[dict[str, Any]]) -> list[list[str]]:
    """The terminal table (:data:`TERMINAL_COLUMNS`) as strings, one row per backend; pairs as
    ``a/b``; the :data:`TERMINAL_FLAGGED` marks appended."""
    return [["/".join(_terminal_text(s, k) for k in keys) for _, keys in TERMINAL_COLUMNS]
            for s in summaries]


def terminal_notes(summaries: Iterable[dict[str, Any]]) -> list[str]:
    """The :data:`TERMINAL_NOTES` of the marks some row of the terminal table carries."""
    rows = list(summaries)
    return [note for key, note in TERMINAL_NOTES.items() if any(s.get(key) for s in rows)]


def _terminal_text(summary: dict[str, Any], key: str) -> str:
    text = terminal_cell(key, summary.get(key))
    if flagged(summary, key, TERMINAL_FLAGGED):
        return text + TERMINAL_FLAGGED[key][1]
    return text


def table_rows(summaries: Iterable[dict[str, Any]]) -> list[list[str]]:
    """The comparison table as strings, one row per backend."""
    return [[table_cell(s, key, fmt) for key, _, fmt in TABLE_COLUMNS] for s in summaries]


def markdown_table(summaries: Iterable[dict[str, Any]]) -> str:
    """The comparison table in GitHub Markdown."""
    headers = [header for _, header, _ in TABLE_COLUMNS]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(summaries)]
    return "\n".join(lines) + "\n"


def summary_csv(summaries: list[dict[str, Any]]) -> str:
    """Every summary key, one row per backend."""
    keys: list[str] = []
    for summary in summaries:
        keys += [k for k in summary if k not in keys]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=keys)
    writer.writeheader()
    for summary in summaries:
        writer.writerow({k: "" if v is None else v for k, v in json_ready(summary).items()})
    return buffer.getvalue()


def write_summaries(out: Path, summaries: list[dict[str, Any]], title: str) -> None:
    """``summary.csv``, ``summary.json`` and ``summary.md`` in ``out``."""
    write_atomic(out / "summary.csv", summary_csv(summaries))
    write_json(out / "summary.json", summaries)
    write_atomic(out / "summary.md", f"# {title}\n\n" + markdown_table(summaries))


def load_runs(out: Path) -> list[dict[str, Any]]:
    """Summaries of the finished runs in ``out/runs``, in the order they were run."""
    runs = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
    return sorted(runs, key=lambda s: s.get("order", 0))
