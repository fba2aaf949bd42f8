"""Files every layer writes: atomically, as plain JSON and CSV, checked before the work.

- :func:`write_atomic`, :func:`write_json`: a reader never sees half a file;
- :func:`json_ready`: numpy scalars to Python, NaN and inf to None;
- :func:`writable_folder`, :func:`writable_file`: fail before the work, not after;
- :func:`remove_partial`: the temporary files an interrupted write left;
- :func:`csv_text`: dictionaries as CSV, every key a column; :func:`read_csv`, back;
- :func:`file_stem`: a backend name as a file name.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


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
        raise ValueError(
            f"{named}: cannot write there ({exc.strerror or type(exc).__name__})"
        ) from None
    return path


def writable_file(path: Path) -> Path:
    """Check that file ``path`` can be written; ``ValueError`` otherwise.

    Its folder is checked by :func:`writable_folder`.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a file")
    writable_folder(path.parent, path)
    return path


def remove_partial(folder: Path) -> list[Path]:
    """Remove the temporary files that interrupted :func:`write_atomic` calls left.

    Those under ``folder``; return them.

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


def csv_text(rows: list[dict[str, Any]]) -> str:
    """Every key of ``rows`` a column, one line per row; None as empty.

    Columns in order of first appearance.
    """
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=keys)
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if v is None else v for k, v in json_ready(row).items()})
    return buffer.getvalue()


def read_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of a CSV file (:func:`csv_text`'s), each cell :func:`csv_value`."""
    with open(path, newline="") as handle:
        return [{k: csv_value(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def csv_value(text: str) -> Any:
    """A CSV cell as a value: None, an int, a float or the text.

    None for an empty cell, an int where the number is written as one.
    """
    if text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        return text
    return (
        int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value
    )
