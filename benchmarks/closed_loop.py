"""Closed-loop figures of docs/harness.md: backends x plants on one scenario.

Runs ``qpbench.compare`` once per plant (every backend, one process, into a
temporary folder unless ``--out``) and prints one Markdown table, a column per
run and a row per summary key, plus the median per-tick cost of the plant step
and bookkeeping (``plant_us``, read from the stored series)::

    python benchmarks/closed_loop.py --backend osqp --backend proxsuite --duration 10

Timings depend on the machine and its load; every other figure is
reproducible (same seed, same numbers).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import qpbench
from qpbench.sim.metrics import METRIC_KEYS
from qpbench.sim.plants import PLANTS
from qpbench.experiments.folders import read_series, series_path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--problem", default="sinusoid", help="scenario name or TOML path (default: sinusoid)"
    )
    parser.add_argument(
        "--backend", action="append", help="backend name, repeatable (default: osqp)"
    )
    parser.add_argument(
        "--plant", action="append", choices=list(PLANTS), help="repeatable (default: both)"
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="seconds (default: the scenario's)"
    )
    parser.add_argument("--formulation", default=None, help="override the scenario's formulation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--mu-gain", action="store_true", help="also run with h0 = 0 to fill mu_gain_pct"
    )
    parser.add_argument("--json", default=None, help="write the summaries to this file")
    parser.add_argument("--out", default=None, help="keep the result folders here (one per plant)")
    return parser.parse_args(argv)


def cell(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def table(summaries: dict[str, dict[str, Any]], plant_us: dict[str, float]) -> str:
    """Markdown: one column per run, one row per summary key, plus the plant_us median."""
    names = list(summaries)
    lines = ["| key | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key in METRIC_KEYS:
        lines.append(f"| {key} | " + " | ".join(cell(summaries[n].get(key)) for n in names) + " |")
    lines.append("| (plant_us median) | " + " | ".join(f"{plant_us[n]:.1f}" for n in names) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    problem = qpbench.load_problem(args.problem, formulation=args.formulation, seed=args.seed)
    backends = args.backend or ["osqp"]
    summaries: dict[str, dict[str, Any]] = {}
    plant_us: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(args.out or scratch)
        for plant in args.plant or list(PLANTS):
            outcome = qpbench.compare(
                problem,
                backends,
                root / plant,
                plant=plant,
                duration=args.duration,
                seed=args.seed,
                mu_gain=args.mu_gain,
                rerun=True,
            )
            for record in sorted(outcome.records, key=lambda r: r["order"]):
                name = f"{record['backend']} / {plant}"
                summaries[name] = record
                plant_us[name] = float(
                    np.median(read_series(series_path(outcome.out, record["backend"]))["plant_us"])
                )
    first = next(iter(summaries.values()))
    print(
        f"{first['problem']}, {first['formulation']}, {first['duration_s']:g} s, seed "
        f"{first['seed']}\n"
    )
    print(table(summaries, plant_us))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(summaries, handle, indent=2)


if __name__ == "__main__":
    main()
