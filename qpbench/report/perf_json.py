"""``qpbench perf --json``: the file of per-tick timings the README's recommendation reads.

One file holds a list of tables, one per formulation timed, each
``{"formulation", "problem", "ticks", "cpu", "environment", "deadline_us",
"plant", "rows": [{"backend", "tick_median_us", "tick_p99_us", ...}]}`` (µs;
``cpu`` is the machine's model name, :func:`qpbench.experiments.environment.cpu_model`).
:func:`read_tables` reads it, and a file holding one table (written before the
list) as well, for :func:`qpbench.report.recommendation.perf_record`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from qpbench.common.files import json_ready, write_json
from qpbench.experiments.environment import environment

Table = dict[str, Any]


def perf_table(
    problem: str,
    formulation: str,
    ticks: int,
    rows: Sequence[Mapping[str, Any]],
    plant: Mapping[str, Any],
    deadline_us: float,
) -> Table:
    """The table of one ``perf`` run: its rows (one per backend, naive paths included), the
    harness's own figures (``plant``) and the machine."""
    machine = environment()
    return json_ready({
        "problem": problem, "formulation": formulation, "ticks": ticks, "cpu": machine["cpu"],
        "environment": machine, "deadline_us": deadline_us, "plant": dict(plant),
        "rows": [dict(row) for row in rows],
    })  # fmt: skip


def write_tables(path: Path, tables: Sequence[Table]) -> None:
    """``tables`` to ``path`` as a JSON list, atomically."""
    write_json(Path(path), list(tables))


def read_tables(path: Path) -> list[Table]:
    """The tables of a ``perf --json`` file: its list, or its one table; none if it is absent."""
    path = Path(path)
    if not path.exists():
        return []
    data = json.loads(path.read_text())
    return list(data) if isinstance(data, list) else [data]
