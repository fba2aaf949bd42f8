"""The layout of a result folder, what the experiments write and the report reads.

Every experiment of :mod:`qpbench.experiments.runner` writes the same layout::

    DIR/config.json                      what the folder holds results of (kind, scenario,
    formulation, ...)
    DIR/environment.json                 the machine (:mod:`qpbench.experiments.environment`)
    DIR/runs/<backend>/<seed>.json       one record per finished run, with its ``config`` (resume
    reads these)
    DIR/series/<backend>/<seed>.csv.gz   a run's time series (gzip CSV, fast level 1), one row per
    stored tick
    DIR/baselines/<backend>/<seed>.json  an h0 = 0 run's mean mu (a comparison's mu gain,
    :mod:`qpbench.experiments.baselines`), with its ``config``
    DIR/.qpbench.lock                    the lock of the process writing the folder
    (:class:`FolderLock`)

and the report adds ``summary.{csv,json,md}`` (a comparison), ``sweep.csv``
and ``report.md`` (a sweep), the figures and ``report.html``.
"""

from __future__ import annotations

import csv
import fcntl
import gzip
import io
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.common.files import file_stem, json_ready, writable_folder, write_atomic, write_json

#: gzip level of the series files: level 1 writes a 10000-tick series about 14x faster than 9, 10 %
#: larger.
SERIES_GZIP_LEVEL = 1


def decimate(series: dict[str, np.ndarray], every: int) -> dict[str, np.ndarray]:
    """Every ``every``-th tick of each series (the summary is always computed on all ticks)."""
    return {name: np.asarray(values)[::every] for name, values in series.items()}


def record_path(out: Path, backend: str, seed: int = 0) -> Path:
    """Where the record of ``backend``'s run from ``seed`` is kept in a result folder."""
    return Path(out) / "runs" / file_stem(backend) / f"{int(seed)}.json"


def baseline_path(out: Path, backend: str, seed: int = 0) -> Path:
    """Where the record of ``backend``'s h0 = 0 run from ``seed`` is kept in a result folder."""
    return Path(out) / "baselines" / file_stem(backend) / f"{int(seed)}.json"


def read_record(out: Path, backend: str, seed: int = 0) -> dict[str, Any] | None:
    """The record of ``backend``'s run from ``seed``; None if there is none (or it is not JSON)."""
    return _read_json(record_path(out, backend, seed))


def _read_json(path: Path) -> dict[str, Any] | None:
    """The JSON object in ``path``; None if there is none (or it is not JSON)."""
    try:
        return json.loads(path.read_text())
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
        table = (
            np.column_stack(list(columns.values())).astype(float) if columns else np.zeros((0, 0))
        )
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
    return {
        key: indices[0] if len(indices) == 1 and key in header else indices
        for key, indices in grouped.items()
    }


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
    return sorted(
        records, key=lambda r: (r.get("order", 0), r.get("backend", ""), r.get("seed", 0))
    )


#: The lock file of a result folder (:class:`FolderLock`).
LOCK_FILE = ".qpbench.lock"


def difference(
    there: dict[str, Any],
    now: dict[str, Any],
    ignore: tuple[str, ...] = (),
    labels: tuple[str, str] = ("there", "now"),
) -> str | None:
    """The first key whose value differs between two configurations: ``key: A there, B now``."""
    for key in dict.fromkeys([*there, *now]):
        if key not in ignore and there.get(key) != now.get(key):
            return f"{key}: {there.get(key)!r} {labels[0]}, {now.get(key)!r} {labels[1]}"
    return None


class FolderBusy(ValueError):
    """Another process holds the lock of a result folder."""


class FolderLock:
    """An exclusive lock on a result folder, held by one process at a time.

    ``fcntl.flock`` on :data:`LOCK_FILE`.

    Entering raises :class:`FolderBusy` at once, naming the holder's pid,
    if another process holds it.  The kernel releases it when the holder
    exits, however it exits; the lock file itself stays.
    """

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / LOCK_FILE
        self.fd: int | None = None

    def __enter__(self) -> "FolderLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise FolderBusy(
                f"{self.path.parent} is in use by another qpbench process (pid {holder}): "
                "wait for it to finish, or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the lock
            self.fd = None


class ResultFolder:
    """A result folder of one configuration: its records, the tasks it holds, the lock.

    ``config`` is what the folder holds results of (``config.json``; every
    record carries it too).  :meth:`open` checks the folder against it and
    takes the lock; only the process that opened it writes records.
    """

    def __init__(self, out: str | Path, config: dict[str, Any]) -> None:
        self.out = Path(out)
        self.config = json.loads(json.dumps(json_ready(config)))  # as it reads back from the file
        self.lock = FolderLock(self.out)

    @contextmanager
    def open(self, rerun: bool = False) -> Iterator["ResultFolder"]:
        """Check, lock and write ``config.json``.

        A folder of another configuration is refused unless ``rerun``.
        """
        writable_folder(self.out).mkdir(parents=True, exist_ok=True)
        with self.lock:
            if not rerun:
                self.check()
            write_json(self.out / "config.json", self.config)
            yield self

    #: Keys of a configuration that say where the scenario file is, not what it is (its digest
    #: does).
    LOCATION_KEYS = ("scenario", "source")

    def check(self) -> None:
        """``ValueError`` naming the first key whose value differs from ``config.json``'s.

        Reads, writes nothing.

        :data:`LOCATION_KEYS` are not compared: a scenario given by name or by path is the same
        file.
        """
        path = self.out / "config.json"
        if not path.exists():
            if self.out.is_dir() and any(p.name != LOCK_FILE for p in self.out.iterdir()):
                raise ValueError(
                    f"{self.out} is not empty and holds no results (no config.json); use another "
                    "--out"
                )
            return
        try:
            previous = json.loads(path.read_text())
        except ValueError:
            raise ValueError(f"{path}: not valid JSON; use another --out") from None
        differs = difference(previous, self.config, self.LOCATION_KEYS)
        if differs:
            raise ValueError(
                f"{self.out} holds results of another configuration ({differs}); pass --rerun or "
                "another --out"
            )

    def done(self, backend: str, seed: int = 0) -> bool:
        """Whether the folder holds a finished run of ``backend`` from ``seed``.

        Finished: not crashed, and recorded with the folder's configuration.
        """
        record = read_record(self.out, backend, seed)
        return record is not None and not record.get("error") and self.same(record.get("config"))

    def same(self, config: dict[str, Any] | None) -> bool:
        """Whether ``config`` (a record's) is the folder's, :data:`LOCATION_KEYS` aside."""
        if not isinstance(config, dict):
            return False
        keys = (set(config) | set(self.config)) - set(self.LOCATION_KEYS)
        return all(config.get(k) == self.config.get(k) for k in keys)

    def write(self, record: dict[str, Any], series: dict[str, Any] | None = None) -> dict[str, Any]:
        """Record a finished run (its series first), with the folder's configuration; the record."""
        if series is not None:
            write_series(self.out, record["backend"], series, record.get("seed", 0))
        record = {**record, "config": self.config}
        write_json(record_path(self.out, record["backend"], record.get("seed", 0)), record)
        return json_ready(record)

    def write_baseline(self, record: dict[str, Any]) -> None:
        """Record a finished h0 = 0 run (:func:`baseline_path`), with the folder's configuration."""
        path = baseline_path(self.out, record["backend"], record.get("seed", 0))
        write_json(path, {**record, "config": self.config})

    def baseline(self, backend: str, seed: int = 0) -> dict[str, Any] | None:
        """The finished h0 = 0 run of ``backend`` from ``seed`` of this configuration, else None."""
        record = _read_json(baseline_path(self.out, backend, seed))
        if record is None or record.get("error") or not self.same(record.get("config")):
            return None
        return record

    def records(self) -> list[dict[str, Any]]:
        """Every record of the folder's configuration, by backend then seed."""
        return [r for r in load_records(self.out) if self.same(r.get("config"))]

    def record_of(self, backend: str, seed: int = 0) -> dict[str, Any] | None:
        """The record of ``backend``'s run from ``seed`` (after it is written), None before."""
        return read_record(self.out, backend, seed)
