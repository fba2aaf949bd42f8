"""``qpbench diff OLD NEW``: two result folders side by side, with a verdict (docs/cli.md).

Both folders are read by :func:`qpbench.report.diff_folders.read_table` (compare,
stress, sweep or bench: the same kind), their rows matched by label, and each
metric of :data:`METRICS` compared by its kind (:class:`Metric`):

- ``error`` (lower is better, ``mu_mean`` higher): regressed when worse by more
  than ``rtol`` of the old value and by more than the metric's absolute floor;
- ``count`` (ticks, runs): regressed when larger by more than ``rtol`` of the old
  count (any count from 0);
- ``share`` (%): regressed when worse by more than ``points`` percentage points;
- ``flag`` (``safe``): regressed from true to false;
- ``time`` (µs): compared as the ratio new / old and regressed only beyond
  ``time_factor`` *and* beyond the noise the folders' own repeated
  measurements show (:func:`qpbench.report.diff_folders.spread`), the larger
  of the two folders'.

A row whose new run crashed is regressed; a row in one folder only is named
(``only old`` / ``only new``) and is no regression.  :func:`diff` returns the
:class:`Diff`; :mod:`qpbench.report.diff_files` shows and writes it (``diff.md``,
``diff.json``).  ``qpbench diff`` exits with status 1 where some line regressed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from qpbench.report.diff_folders import Table, read_table

#: Verdicts of a line, the one vocabulary of the terminal, ``diff.md`` and ``diff.json``.
REGRESSED, IMPROVED, WITHIN, SAME = "regressed", "improved", "within", "same"
ONLY_OLD, ONLY_NEW, CRASHED = "only old", "only new", "crashed"
#: Verdicts that make ``qpbench diff`` exit with status 1.
FAILING = (REGRESSED, CRASHED)
#: Verdicts of a row in one folder only.
ONE_SIDED = (ONLY_OLD, ONLY_NEW)


@dataclass(frozen=True)
class Thresholds:
    """How much worse a metric may get before it counts as regressed (docs/cli.md, ``diff``).

    ``rtol``: relative, for errors and counts (10 %); ``points``: percentage points, for
    shares (1 point); ``time_factor``: the ratio new / old of a timing below which it is
    never flagged (1.5; the folders' own noise widens it); ``overrides``: a metric key's own
    threshold in its kind's unit (``--threshold KEY=VALUE``).
    """

    rtol: float = 0.10
    points: float = 1.0
    time_factor: float = 1.5
    overrides: Mapping[str, float] = field(default_factory=dict)

    def of(self, metric: "Metric") -> float:
        """The threshold of ``metric``: its override, its own default, else its kind's."""
        if metric.key in self.overrides:
            return float(self.overrides[metric.key])
        if metric.default is not None:
            return metric.default
        return {"time": self.time_factor, "share": self.points}.get(metric.kind, self.rtol)


@dataclass(frozen=True)
class Metric:
    """A compared key: its table label, kind (module docstring) and direction.

    ``floor``: an absolute change below which an ``error`` is never flagged; ``missing``:
    the value a null stands for (``convergence_time_s`` null: never converged, inf);
    ``default``: a threshold of its own instead of its kind's.
    """

    key: str
    label: str
    kind: str
    higher_better: bool = False
    floor: float = 0.0
    missing: float | None = None
    default: float | None = None


_RUN_METRICS = (
    Metric("tip_rms_mm", "tip RMS [mm]", "error", floor=1e-3),
    Metric("tip_max_mm", "tip max [mm]", "error", floor=1e-3),
    Metric("rcm_rms_mm", "RCM RMS [mm]", "error", floor=1e-3),
    Metric("rcm_max_mm", "RCM max [mm]", "error", floor=1e-3),
    Metric("mu_mean", "mu mean", "error", higher_better=True, floor=1e-4),
    Metric("convergence_time_s", "conv. [s]", "error", floor=1e-3, missing=math.inf),
    Metric("failures", "failures", "count"),
    Metric("command_violations", "cmd limit viol.", "count"),
    Metric("unverified_steps", "unverified", "count"),
    Metric("safe", "safe", "flag"),
    Metric("solve_us_median", "solve med [us]", "time"),
    Metric("solve_us_p99", "solve p99 [us]", "time"),
    Metric("tick_us_median", "tick med [us]", "time"),
    Metric("deadline_miss_pct", "deadline miss [%]", "share", default=5.0),
)
_SWEEP_METRICS = (
    Metric("converged_pct", "converged [%]", "share", higher_better=True),
    Metric("safe_pct", "safe [%]", "share", higher_better=True),
    Metric("crashed", "crashed runs", "count"),
    Metric("failed_tick_runs", "runs w/ failures", "count"),
    Metric("unverified_steps_runs", "runs unverified", "count"),
    Metric("convergence_time_s_median", "conv. med [s]", "error", floor=1e-3, missing=math.inf),
    Metric("tip_max_mm_median", "tip max med [mm]", "error", floor=1e-3),
    Metric("rcm_max_mm_median", "RCM max med [mm]", "error", floor=1e-3),
    Metric("rcm_max_mm_max", "RCM max max [mm]", "error", floor=1e-3),
    Metric("tip_rms_steady_mm_p95", "tip steady p95", "error", floor=1e-3),
    Metric("solve_us_median", "solve med [us]", "time"),
    Metric("deadline_miss_pct", "deadline miss [%]", "share", default=5.0),
)
_BENCH_METRICS = (
    Metric("success_rate", "success [%]", "share", higher_better=True),
    Metric("found_rate", "found [%]", "share", higher_better=True),
    Metric("primal_residual_p95", "primal res. p95", "error", floor=1e-9),
    Metric("qdot_error_p95", "qdot err. p95", "error", floor=1e-9),
    Metric("runtime_median_us", "median [us]", "time"),
    Metric("runtime_p95_us", "p95 [us]", "time"),
)
#: The metrics compared per folder kind.
METRICS: Mapping[str, tuple[Metric, ...]] = {
    "compare": _RUN_METRICS,
    "stress": _RUN_METRICS,
    "sweep": _SWEEP_METRICS,
    "bench": _BENCH_METRICS,
}


@dataclass(frozen=True)
class Line:
    """One row's metric in both folders: the values, the change, the threshold and the verdict."""

    row: str
    key: str
    label: str
    old: Any
    new: Any
    change: str
    threshold: str
    verdict: str


@dataclass
class Diff:
    """What :func:`diff` found: the folders, their kind, differing configuration keys, the lines."""

    old: Path
    new: Path
    kind: str
    thresholds: Thresholds
    config_differences: dict[str, tuple[Any, Any]]
    lines: list[Line]

    @property
    def regressions(self) -> list[Line]:
        """The lines that fail the comparison (:data:`FAILING`)."""
        return [line for line in self.lines if line.verdict in FAILING]

    @property
    def exit_status(self) -> int:
        """1 where some line regressed (the CI gate), else 0."""
        return 1 if self.regressions else 0


def diff(old: str | Path, new: str | Path, thresholds: Thresholds | None = None) -> Diff:
    """Compare the result folders ``old`` and ``new`` (module docstring).

    Raises ``ValueError`` when either is not a result folder or the two are of different kinds.
    """
    thresholds = thresholds or Thresholds()
    before, after = read_table(Path(old)), read_table(Path(new))
    if before.kind != after.kind:
        raise ValueError(
            f"{old} is a {before.kind} folder and {new} a {after.kind} folder: "
            "diff compares folders of one kind"
        )
    unknown = sorted(set(thresholds.overrides) - {m.key for m in METRICS[after.kind]})
    if unknown:
        known = ", ".join(m.key for m in METRICS[after.kind])
        raise ValueError(f"--threshold: no metric {unknown[0]!r} in a {after.kind} diff: {known}")
    lines = [
        line
        for row in _labels(before, after)
        for line in _row_lines(row, before, after, thresholds)
    ]
    differences = _config_differences(before, after)
    return Diff(Path(old), Path(new), after.kind, thresholds, differences, lines)


def _labels(before: Table, after: Table) -> list[str]:
    """The row labels of both folders: the old folder's order, then the new folder's own."""
    return list(dict.fromkeys([*before.rows, *after.rows]))


def _config_differences(before: Table, after: Table) -> dict[str, tuple[Any, Any]]:
    """The configuration keys whose values differ (the scenario's location aside)."""
    keys = dict.fromkeys([*before.config, *after.config])
    return {
        k: (before.config.get(k), after.config.get(k))
        for k in keys
        if k not in ("source", "scenario") and before.config.get(k) != after.config.get(k)
    }


def _row_lines(label: str, before: Table, after: Table, thresholds: Thresholds) -> list[Line]:
    """The lines of one row: a line per metric, or one line where the row is not comparable."""
    old, new = before.rows.get(label), after.rows.get(label)
    if old is None or new is None:
        verdict = ONLY_NEW if old is None else ONLY_OLD
        return [Line(label, "", "(row)", None, None, "", "", verdict)]
    if new.get("error") and not old.get("error"):
        return [Line(label, "error", "(run)", None, new["error"], "", "", CRASHED)]
    lines = []
    for metric in METRICS[after.kind]:
        if metric.key in old or metric.key in new:
            noise = max(
                before.noise.get((label, metric.key), 1.0),
                after.noise.get((label, metric.key), 1.0),
            )
            value = old.get(metric.key), new.get(metric.key)
            lines.append(compare_metric(label, metric, *value, thresholds.of(metric), noise))
    return lines


def compare_metric(
    row: str, metric: Metric, old: Any, new: Any, threshold: float, noise: float = 1.0
) -> Line:
    """The :class:`Line` of ``metric`` from ``old`` to ``new`` against ``threshold``.

    ``noise`` (a ratio >= 1) widens a timing's threshold to the spread of the folders'
    repeated measurements.
    """
    limit = _threshold_text(metric, threshold, noise)
    line = Line(row, metric.key, metric.label, old, new, "", limit, SAME)
    if old == new:
        return line
    if metric.kind == "flag":
        return replace(line, verdict=IMPROVED if new else REGRESSED if old else WITHIN)
    a, b = _number(old, metric), _number(new, metric)
    if a is None or b is None:
        return replace(line, change="n/a", verdict=WITHIN)
    if metric.kind == "time":
        return _time_line(line, a, b, max(threshold, noise))
    worse = (a - b) if metric.higher_better else (b - a)
    change = _change_text(metric, a, b)
    if worse == 0 or (math.isinf(a) and math.isinf(b)):
        return replace(line, change=change, verdict=SAME if a == b else WITHIN)
    return replace(line, change=change, verdict=_verdict(metric, a, worse, threshold))


def _number(value: Any, metric: Metric) -> float | None:
    """A value as a float (a null as the metric's ``missing``), None where it is none."""
    if value is None:
        return metric.missing
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def _verdict(metric: Metric, old: float, worse: float, threshold: float) -> str:
    """``regressed`` (``improved``) where worse (better) by more than the threshold.

    The threshold: ``threshold`` points for a share, else ``threshold`` of the old value and
    the metric's floor; ``within`` otherwise.
    """
    if math.isinf(worse):
        return REGRESSED if worse > 0 else IMPROVED
    if metric.kind == "share":
        limit = threshold
    else:
        limit = max(threshold * abs(old), metric.floor) if math.isfinite(old) else math.inf
    if abs(worse) <= limit:
        return WITHIN
    return REGRESSED if worse > 0 else IMPROVED


def _time_line(line: Line, old: float, new: float, factor: float) -> Line:
    """A timing compared as a ratio: regressed above ``factor``, improved below its inverse."""
    if old <= 0 or new <= 0:
        return replace(line, change="n/a", verdict=WITHIN)
    ratio = new / old
    verdict = REGRESSED if ratio > factor else IMPROVED if ratio < 1 / factor else WITHIN
    return replace(line, change=f"x{ratio:.2f}", verdict=verdict)


def _change_text(metric: Metric, old: float, new: float) -> str:
    """A change as the tables show it: ``+12%``, ``x35``, ``+3``, ``+1.2 pt``, ``never``, ``now``.

    Relative (``x35`` from 10 times on), a count from 0, a share, to inf or from inf.
    """
    if math.isinf(old) or math.isinf(new):
        return "never" if math.isinf(new) else "now"
    if metric.kind == "share":
        return f"{new - old:+.3g} pt"
    if old == 0:
        return f"{new - old:+.6g}"
    if old > 0 and new / old >= 10:
        return f"x{new / old:.3g}"
    return f"{100 * (new - old) / abs(old):+.3g}%"


def _threshold_text(metric: Metric, threshold: float, noise: float) -> str:
    """The threshold as the tables show it: ``10%``, ``1 pt``, ``x1.5`` (the noise's: ``~x1.8``)."""
    if metric.kind == "flag":
        return "true"
    if metric.kind == "time":
        return f"x{threshold:.2g}" if noise <= threshold else f"~x{noise:.2g}"
    if metric.kind == "share":
        return f"{threshold:g} pt"
    return f"{100 * threshold:g}%"
