"""``report.html``: one self-contained page for a result folder.

The page (:func:`write_report`) holds, with no network access needed:

- warnings for unsafe or failing runs (:func:`run_warnings`);
- for a comparison, the paper's claims checked against the numbers, per
  backend (:func:`check_claims`);
- the summary table, sortable by clicking a header (units in the headers);
- every PNG figure of the folder, embedded as a base64 data URI;
- the configuration (``config.json``, ``test_set.json``), every backend's
  settings in force after the preset and ``--set`` (``settings.json``:
  :func:`settings_html`) and the environment (Python, package versions, CPU,
  its frequency governor, boost and load, the checksum of the non-timing
  results: :func:`environment_html`, recorded in ``environment.json`` at run
  time by :func:`record_environment`).

Folders it reads (:func:`read_folder`): a ``qpbench compare`` folder
(``summary.json``, one row per backend), a ``qpbench bench`` folder
(``aggregate.json``), or any folder with a ``summary.json`` (a list of flat
objects) or ``summary.csv``, and PNG figures, such as a sweep's.
"""

from __future__ import annotations

import base64
import html
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qpbench.report.claims import CLAIM_RTOL, Verdict, check_claims, vprnn_row
from qpbench.report.tables import TABLE_COLUMNS, flagged, format_cell, table_cell
from qpbench.common.files import json_ready, read_csv, write_atomic
from qpbench.common.verdicts import UNSAFE, agreement_word
from qpbench.sim.safety import warning_label, warnings_of
from qpbench.experiments.environment import cpu_model, environment  # noqa: F401 - re-exported for the page

#: Safety keys of a run summary (shown, and warned about, where a summary has them).
SAFETY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("tip_breach_s", "tip breach [s]", "{:.3f}"),
    ("held_ticks", "held ticks", "{}"),
)
#: Columns of an instance benchmark's ``aggregate.json``.
BENCH_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("formulation", "formulation", "{}"),
    ("backend", "backend", "{}"),
    ("preset", "preset", "{}"),
    ("mode", "mode", "{}"),
    ("instances", "instances", "{}"),
    ("success_rate", "success [%]", "{:.1f}"),
    ("success_ref_rate", "success w/ ref. [%]", "{:.1f}"),
    ("found_rate", "found [%]", "{:.1f}"),
    ("failed", "failed (left out of the runtimes)", "{}"),
    ("runtime_median_us", "median [us]", "{:.1f}"),
    ("runtime_p95_us", "p95 [us]", "{:.1f}"),
    ("runtime_sgm_ratio", "SGM ratio", "{:.1f}"),
    ("primal_residual_p50", "primal res. p50", "{:.1e}"),
    ("primal_residual_p95", "primal res. p95", "{:.1e}"),
    ("qdot_error_p95", "qdot err. p95 [rad/s]", "{:.1e}"),
)
#: Columns of a bench folder's ``warm_gain.json`` (:func:`qpbench.report.bench_report.warm_gain`).
WARM_GAIN_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("formulation", "formulation", "{}"),
    ("backend", "backend", "{}"),
    ("preset", "preset", "{}"),
    ("instances", "instances", "{}"),
    ("cold_median_us", "cold median [us]", "{:.1f}"),
    ("warm_median_us", "warm median [us]", "{:.1f}"),
    ("ratio_median", "cold / warm (median)", "{:.2f}"),
)
#: Units of generic columns, by the key's suffix.
UNIT_SUFFIXES = {"_mm": "mm", "_us": "us", "_s": "s", "_pct": "%", "_rate": "%", "_rad": "rad"}
#: Captions of the figures qpbench writes; other PNGs are shown under their file name.
CAPTIONS = {
    "fig4_trajectory.png": (
        "Fig. 4: tool-tip position against the desired path (black dashes, on top)."
    ),
    "fig5_tip_error.png": "Fig. 5: tip error |E_end| over time (the paper bounds it by 5 mm).",
    "fig6_rcm_error.png": "Fig. 6: RCM error |E_rcm| over time (the paper bounds it by 15 mm).",
    "fig7_manipulability.png": "Fig. 7: manipulability index mu over time.",
    "fig8_joint_angles.png": "Fig. 8: joint angles.",
    "latency.png": (
        "Solve time per tick over every solved tick (the table's median, p95, p99 and max), "
        "fastest median on top; held ticks left out and counted."
    ),
    "pareto.png": (
        "Accuracy against median solve latency: lower left is better, the dashed line is the "
        "Pareto front."
    ),
    "stress.png": (
        "Stress scenarios: RCM and tip maxima against the paper's bounds, and held ticks."
    ),
}


@dataclass
class Folder:
    """What a report shows of a result folder (see :func:`read_folder`)."""

    path: Path
    kind: str  # "compare", "bench" or "table"
    title: str
    rows: list[dict[str, Any]]
    columns: tuple[tuple[str, str, str], ...]
    config: dict[str, Any] = field(default_factory=dict)
    environment: dict[str, Any] | None = None
    figures: list[Path] = field(default_factory=list)
    floor: dict[str, Any] | None = None  # floor.json of a stress folder (qpbench.experiments.floor)
    settings: dict[str, Any] | None = None  # settings.json: each backend's settings in force
    warm_gain: list[dict[str, Any]] | None = None  # warm_gain.json of a bench folder


# ---------------------------------------------------------------- environment


# ---------------------------------------------------------------- reading a folder


def read_folder(folder: Path) -> Folder:
    """The table, configuration, environment and figures of a compare, bench or generic folder.

    Raises ``ValueError`` if the folder has no table (``summary.json``,
    ``aggregate.json`` or ``summary.csv``).
    """
    folder = Path(folder)
    config = _json(folder / "config.json") or {}
    if (folder / "aggregate.json").exists():
        meta = _json(folder / "test_set.json") or {}
        rows, kind, columns = _json(folder / "aggregate.json"), "bench", BENCH_COLUMNS
        title = f"Instance benchmark: {meta.get('problem', folder.name)}"
        config = {**config, **meta}
    elif (folder / "summary.json").exists() or (folder / "summary.csv").exists():
        rows = (
            _json(folder / "summary.json")
            if (folder / "summary.json").exists()
            else read_csv(folder / "summary.csv")
        )
        kind = (
            "compare"
            if rows and all("backend" in r for r in rows) and any("tip_max_mm" in r for r in rows)
            else "table"
        )
        columns = compare_columns(rows) if kind == "compare" else generic_columns(rows)
        title = (
            _compare_title(config, folder)
            if kind == "compare"
            else config.get("title", folder.name)
        )
    else:
        raise ValueError(
            f"{folder} holds no summary table (summary.json, summary.csv or aggregate.json)"
        )
    return Folder(
        folder,
        kind,
        title,
        list(rows),
        columns,
        config,
        _json(folder / "environment.json"),
        figure_files(folder),
        _json(folder / "floor.json"),
        _json(folder / "settings.json"),
        _json(folder / "warm_gain.json"),
    )


def _json(path: Path) -> Any:
    return json.loads(path.read_text()) if path.exists() else None


def _compare_title(config: Mapping[str, Any], folder: Path) -> str:
    if not config:
        return folder.name
    return (
        f"{config.get('problem', folder.name)} ({config.get('formulation', '?')} formulation, "
        f"{config.get('plant', '?')} plant, {config.get('duration_s', '?')} s)"
    )


def compare_columns(rows: Sequence[Mapping[str, Any]]) -> tuple[tuple[str, str, str], ...]:
    """:data:`~qpbench.report.tables.TABLE_COLUMNS`, plus the safety columns some row has.

    Those of :data:`SAFETY_COLUMNS`.
    """
    return TABLE_COLUMNS + tuple(c for c in SAFETY_COLUMNS if any(c[0] in r for r in rows))


def generic_columns(rows: Sequence[Mapping[str, Any]]) -> tuple[tuple[str, str, str], ...]:
    """Every key of ``rows`` with scalar values, in order, headed by :func:`header`."""
    keys = list(
        dict.fromkeys(k for r in rows for k, v in r.items() if not isinstance(v, (dict, list)))
    )
    return tuple(
        (k, header(k), "{:.4g}" if any(isinstance(r.get(k), float) for r in rows) else "{}")
        for k in keys
    )


def header(key: str) -> str:
    """A column header with its unit from the key's suffix: ``tip_rms_mm`` -> ``tip rms [mm]``."""
    for suffix, unit in UNIT_SUFFIXES.items():
        if key.endswith(suffix):
            return f"{key[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return key.replace("_", " ")


def figure_files(folder: Path) -> list[Path]:
    """The folder's PNG figures.

    qpbench's own in :data:`CAPTIONS` order, then the others by name.
    """
    order = {name: i for i, name in enumerate(CAPTIONS)}
    return sorted(Path(folder).glob("*.png"), key=lambda p: (order.get(p.name, len(order)), p.name))


# ---------------------------------------------------------------- warnings and claims


def run_warnings(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per problem of a run: a crash, failed (held) ticks, and the safety warnings.

    The warnings are those of :func:`qpbench.sim.safety.warnings_of` (``BACKEND UNSAFE: ...``
    where they make the run unsafe).
    """
    lines = []
    for r in rows:
        name = r.get("backend", "?")
        if r.get("error"):
            lines.append(f"{name}: run crashed: {r['error']}")
        if r.get("failures") and not r.get("held_ticks"):  # else warnings_of says it, with when
            first = f" (first: {r['first_failure']})" if r.get("first_failure") else ""
            lines.append(
                f"{name}: {r['failures']} of {r.get('ticks', '?')} ticks failed and held the "
                f"robot{first}"
            )
        notices = warnings_of(dict(r))
        lines += [f"{warning_label(name, n)}: {n.text}" for n in notices]
        if r.get("safe") is False and not any(n.unsafe for n in notices):
            lines.append(f"{name} {UNSAFE}: unsafe run (safe = false)")
    return lines


def bench_warnings(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per backend of an instance benchmark that reported no success on some instances.

    No success: not found.
    """
    worst: dict[str, Mapping[str, Any]] = {}
    for r in rows:
        if r.get("found_rate", 100.0) < 100.0 and r["found_rate"] < worst.get(r["backend"], {}).get(
            "found_rate", 101
        ):
            worst[r["backend"]] = r
    return [
        f"{name}: no success reported on {100 - r['found_rate']:.1f}% of the {r['formulation']} "
        f"instances ({r['preset']}, {r['mode']}; its worst case)"
        for name, r in worst.items()
    ]


# ---------------------------------------------------------------- the page


STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 1400px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
.meta { color: #666; }
.warnings { background: #fdecea; border-left: 4px solid #d62728; padding: 0.5em 1em; }
.ok { background: #edf7ed; border-left: 4px solid #2ca02c; padding: 0.5em 1em; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #ddd; padding: 2px 6px; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; cursor: pointer; user-select: none; position: sticky; top: 0; white-space: normal;
     vertical-align: bottom; min-width: 3.5em; }
th[data-order="asc"]::after { content: " \\25B2"; } th[data-order="desc"]::after { content: " \\25BC"; }
td:first-child, th:first-child { text-align: left; }
tr.bad td { background: #fdecea; } td.flag { color: #b71c1c; font-weight: bold; }
td.agree { color: #1b7a1b; text-align: left; } td.disagree { color: #b71c1c; text-align: left; }
td.not-judged { color: #666; text-align: left; }
td small { color: #666; } .scroll { overflow-x: auto; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; }
pre { background: #f6f6f6; padding: 0.7em; overflow-x: auto; }
"""  # noqa: E501 (CSS kept byte-identical: committed report.html files regenerate unchanged)

#: Sorts a ``table.sortable`` by the clicked column: numbers as numbers, text as text, empty cells
#: last.
SCRIPT = """
function qpbenchCompare(x, y, ascending) {
  if (x === "" || y === "") { return (x === "") - (y === ""); }
  const a = Number(x), b = Number(y);
  const d = (isNaN(a) || isNaN(b)) ? x.localeCompare(y) : a - b;
  return ascending ? d : -d;
}
document.querySelectorAll("table.sortable").forEach(function (table) {
  const headers = table.tHead.rows[0].cells;
  Array.from(headers).forEach(function (th, column) {
    th.addEventListener("click", function () {
      const ascending = th.dataset.order !== "asc";
      Array.from(headers).forEach(function (h) { delete h.dataset.order; });
      th.dataset.order = ascending ? "asc" : "desc";
      const body = table.tBodies[0];
      const rows = Array.from(body.rows);
      rows.sort(function (r, s) {
        return qpbenchCompare(r.cells[column].dataset.v, s.cells[column].dataset.v, ascending);
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _sort_value(value: Any) -> str:
    """What a cell sorts by (``data-v``): the raw number, the text, or empty for a missing value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, bool):
        return str(int(value))
    return repr(value) if isinstance(value, (int, float)) else str(value)


def table_html(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[tuple[str, str, str]], table_id: str
) -> str:
    """A sortable table; a row with a crash, failures or an unsafe flag is marked ``bad``, a
    :data:`~qpbench.report.tables.FLAGGED` cell (``accel_max`` above the robot's limit) ``flag``."""
    head = "".join(f"<th>{_esc(title)}</th>" for _, title, _ in columns)
    body = []
    for r in rows:
        bad = r.get("error") or r.get("failures") or r.get("safe") is False or r.get("held_ticks")
        cells = "".join(
            f'<td data-v="{_esc(_sort_value(r.get(k)))}"'
            f"{' class=flag' if flagged(r, k) else ''}>"
            f"{_esc(table_cell(r, k, fmt))}</td>"
            for k, _, fmt in columns
        )
        body.append(f"<tr{' class=bad' if bad else ''}>{cells}</tr>")
    return (
        f'<div class="scroll"><table class="sortable" id="{table_id}">'
        f"<thead><tr>{head}</tr></thead>"
        f"<tbody>{''.join(body)}</tbody></table></div>"
    )


def _verdict_cell(verdict: Verdict | None) -> str:
    """``agree``/``disagree``/``not judged`` coloured, the short reason after it.

    The words are :func:`~qpbench.common.verdicts.agreement_word`'s, the numbers the cell's
    tooltip.
    """
    if verdict is None:
        return '<td data-v="">-</td>'
    word = agreement_word(verdict.agree)
    return (
        f'<td class="{word.replace(" ", "-")}" data-v="{word}" title="{_esc(verdict.detail)}">'
        f"{word} <small>{_esc(verdict.reason)}</small></td>"
    )


def _claim_count(text: str, verdicts: Sequence[Verdict]) -> str:
    """``<li>`` of one claim: agree for how many of the backends judged, why the others are not."""
    judged = [v for v in verdicts if v.judged]
    reasons = sorted({v.reason for v in verdicts if not v.judged})
    skipped = len(verdicts) - len(judged)
    why = f"; not judged for {skipped} ({_esc('; '.join(reasons))})" if skipped else ""
    return (
        f"<li><b>{text}</b>: agree for {sum(bool(v.agree) for v in judged)} of {len(judged)} "
        f"backends judged{why}</li>"
    )


def claims_html(rows: Sequence[Mapping[str, Any]]) -> str:
    """The claims section: what the paper says, and one row of verdicts per backend."""
    claims = check_claims(rows)
    vprnn = vprnn_row(rows)
    counts = []
    for key, text in (
        ("tip", "tip error within 5 mm"),
        ("rcm", "RCM error within 15 mm"),
        ("best", "VPRNN best"),
        ("convergence", "VPRNN fastest convergence"),
    ):
        counts.append(_claim_count(text, [c[key] for c in claims if c[key] is not None]))
    against = (
        f"VPRNN is <code>{_esc(vprnn['backend'])}</code>, compared with each other backend "
        f"(metrics equal within {CLAIM_RTOL:.0%} count as not better)"
        if vprnn
        else "no VPRNN run in this folder: the VPRNN claims are not checked"
    )
    head = (
        "<tr><th>backend</th><th>tip max &le; 5 mm</th><th>RCM max &le; 15 mm</th>"
        "<th>VPRNN better (tip RMS, RCM RMS, mean mu)</th><th>VPRNN converges faster</th></tr>"
    )
    body = "".join(
        f"<tr><td data-v='{_esc(c['backend'])}'>{_esc(c['backend'])}</td>"
        + "".join(_verdict_cell(c[k]) for k in ("tip", "rcm", "best", "convergence"))
        + "</tr>"
        for c in claims
    )
    return (
        "<h2>The paper's claims against these numbers</h2>"
        "<p>Hu et al., Sec. V: &ldquo;all the errors of the end-effector are constrained [...] "
        "within 5mm&rdquo;, &ldquo;the RCM error is also [...] within 15mm&rdquo;, &ldquo;VPRNN "
        "has the best ability to guarantee task tracking, RCM constraint, manipulability, and has "
        "the fastest convergence rate&rdquo;. Bounds are checked on the maxima over the run; "
        f"{against}; convergence: both errors below 1 mm for good "
        "(<code>convergence_time_s</code>).</p>"
        f"<ul>{''.join(counts)}</ul>"
        "<p class=meta>Hover a verdict for its numbers.</p>"
        f'<div class="scroll"><table class="sortable" id="claims"><thead>{head}</thead>'
        f"<tbody>{body}</tbody></table></div>"
    )


#: Columns of the floor table of a stress folder (``floor.json``, :mod:`qpbench.experiments.floor`).
FLOOR_COLUMNS = (
    ("rcm_max_mm", "this plant"),
    ("kinematic", "kinematic"),
    ("dynamic_replay", "dynamic, open loop"),
    ("stiff_replay", "stiff, open loop"),
    ("stiff_closed_loop", "stiff, closed loop"),
)


def floor_html(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> str:
    """The plant-or-controller section of a stress folder: the scenario's verdict, a row per run.

    Rows whose run no longer matches what the floor was computed against
    (another ``safe`` or RCM max in the summary table) are named as stale.
    """
    runs = summary.get("runs", {})
    stale = [r["backend"] for r in rows if _floor_key(runs.get(r["backend"], {})) != _floor_key(r)]
    head = (
        "<tr><th>backend</th><th>verdict</th>"
        + "".join(f"<th>RCM max [mm]: {_esc(t)}</th>" for _, t in FLOOR_COLUMNS)
        + "<th>why</th></tr>"
    )
    body = "".join(_floor_row(name, run) for name, run in runs.items())
    note = (
        f"<p class=warnings>Stale for {_esc(', '.join(stale))}: the runs changed after the "
        "floors were computed; rerun <code>qpbench stress</code>.</p>"
        if stale
        else ""
    )
    stiff = summary.get("stiff") or {}
    kp = f"{max(stiff['kp']):g} Nm/rad" if stiff.get("kp") else "stiffer"
    return (
        f"<h2 id=floor>Plant or controller: {_esc(summary.get('label', '?'))}</h2>"
        f"<p>{_esc(summary.get('headline', ''))}</p>"
        "<p class=meta>An unsafe run is the controller's when the controller is unsafe on "
        "the kinematic plant too (perfect tracking of its own commands), the plant's when it "
        "is safe there. Open loop: the kinematic run's commands replayed on the plant; stiff: "
        f"{_esc(kp)} joints (docs/harness.md, <i>Plant floors</i>).</p>{note}"
        f'<div class="scroll"><table class="sortable" id="floor-table"><thead>{head}</thead>'
        f"<tbody>{body}</tbody></table></div>"
    )


def _floor_key(run: Mapping[str, Any]) -> tuple[Any, Any]:
    """What a floor summary must agree on with the summary table: ``safe`` and the RCM max."""
    return run.get("safe"), run.get("rcm_max_mm")


def _floor_row(name: str, run: Mapping[str, Any]) -> str:
    """A row of :func:`floor_html`: the verdict, the RCM maxima of :data:`FLOOR_COLUMNS`, why."""
    verdict = run.get("verdict")
    parts = [(run.get(key) or {}).get("rcm_max_mm") for key, _ in FLOOR_COLUMNS[1:]]
    values = [run.get("rcm_max_mm"), *parts]
    cells = "".join(
        f'<td data-v="{_esc(_sort_value(v))}">{_esc(format_cell(v, "{:.3g}"))}</td>' for v in values
    )
    return (
        f"<tr{' class=bad' if verdict in ('controller', 'plant') else ''}>"
        f"<td data-v='{_esc(name)}'>{_esc(name)}</td>"
        f"<td data-v='{_esc(verdict or '')}'>{_esc(verdict or '-')}</td>{cells}"
        f"<td style='text-align:left'>{_esc(run.get('reason', ''))}</td></tr>"
    )


def figures_html(figures: Sequence[Path]) -> str:
    """Every figure as an ``<img>`` with a base64 PNG data URI and its caption."""
    parts = []
    for path in figures:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        caption = CAPTIONS.get(path.name, path.name)
        parts.append(
            f'<figure id="{_esc(path.stem)}"><img alt="{_esc(path.name)}" '
            f'src="data:image/png;base64,{data}">'
            f"<figcaption><code>{_esc(path.name)}</code>: {_esc(caption)}</figcaption></figure>"
        )
    return "".join(parts)


def environment_html(recorded: Mapping[str, Any] | None) -> str:
    """The environment of the runs (``environment.json``).

    Else of the machine writing the page, said so.
    """
    env = recorded or environment()
    origin = (
        "recorded when the results were computed"
        if recorded
        else "of the machine that wrote this page (the folder has no environment.json)"
    )
    packages = "".join(
        f"<tr><td>{_esc(name)}</td><td>{_esc(version or 'not installed')}</td></tr>"
        for name, version in env.get("packages", {}).items()
    )
    return (
        f"<h2>Environment</h2><p class=meta>{origin}, {_esc(env.get('recorded', ''))}</p>"
        f"<p>{_esc(env.get('python'))} on {_esc(env.get('platform'))}; "
        f"CPU: {_esc(env.get('cpu'))}, {_esc(env.get('cpu_count'))} logical cores.</p>"
        f"{machine_html(env)}"
        "<table><thead><tr><th>package</th><th>version</th></tr></thead>"
        f"<tbody>{packages}</tbody></table>"
    )


#: The machine's keys of ``environment.json`` that :func:`machine_html` shows, with their words.
MACHINE_FIELDS = (
    ("cpu_id", "CPU family, model, stepping"),
    ("cpu_mhz", "clock at the start [MHz]"),
    ("virtualized", "virtualized (hypervisor flag)"),
    ("frequency_governor", "frequency governor"),
    ("boost", "boost"),
    ("load_average", "load average at the start (1, 5, 15 min)"),
    ("results_sha256", "SHA-256 of the non-timing results"),
    ("results_checksum_of", "checksum of"),
)


def machine_html(env: Mapping[str, Any]) -> str:
    """A table of what the environment says of the CPU, its scaling and load, and the checksum.

    ``not readable here`` where the machine did not say; ``not recorded`` where the record
    was written before the key.
    """
    rows = "".join(
        f"<tr><td>{_esc(label)}</td><td>{_esc(_machine_value(env, key))}</td></tr>"
        for key, label in MACHINE_FIELDS
    )
    return f"<table id=machine><tbody>{rows}</tbody></table><p></p>"


def _machine_value(env: Mapping[str, Any], key: str) -> str:
    if key not in env:
        return "not recorded"
    value = env[key]
    if value is None:
        return "not readable here"
    if isinstance(value, list):
        return ", ".join(map(str, value))
    return str(value)


def warm_gain_html(gains: Sequence[Mapping[str, Any]]) -> str:
    """What warm starting gains each solver (a bench folder's ``warm_gain.json``)."""
    return (
        "<h2>What warm starting gains</h2><p class=meta>Per solver and preset, on the instances "
        "both modes solved (the warm sequence's first, solved after a reset, left out): the "
        "median runtimes and the median of the per-instance ratios cold / warm (above 1: warm "
        "starting is faster).</p>" + table_html(gains, WARM_GAIN_COLUMNS, "warm-gain")
    )


def settings_html(settings: Mapping[str, Mapping[str, Any]] | None) -> str:
    """Each backend's settings in force (``settings.json``), a row per backend.

    Its preset, accuracy, and every setting and solver option as ``key = value``.
    """
    if not settings:
        return ""
    body = "".join(
        f"<tr><td data-v='{_esc(name)}'>{_esc(name)}</td>"
        f"<td data-v='{_esc(values.get('preset', ''))}'>{_esc(values.get('preset', '-'))}</td>"
        f"<td data-v='{_esc(values.get('accuracy', ''))}'>{_esc(values.get('accuracy', '-'))}</td>"
        f"<td style='text-align:left'>{_esc(settings_text(values))}</td></tr>"
        for name, values in settings.items()
    )
    head = "<tr><th>backend</th><th>preset</th><th>accuracy</th><th>settings in force</th></tr>"
    return (
        "<h2>Backend settings</h2><p class=meta>After the preset and <code>--set</code>, as "
        "each backend ran (<code>settings.json</code>).</p>"
        f'<div class="scroll"><table class="sortable" id="settings"><thead>{head}</thead>'
        f"<tbody>{body}</tbody></table></div>"
    )


def settings_text(values: Mapping[str, Any], prefix: str = "") -> str:
    """``key = value; ...`` of a backend's settings, a nested table's keys as ``options.key``.

    Preset and accuracy are left out: they have their columns.
    """
    parts = []
    for key, value in values.items():
        if not prefix and key in ("preset", "accuracy"):
            continue
        if isinstance(value, Mapping):
            parts.append(settings_text(value, f"{prefix}{key}.") or f"{prefix}{key} = {{}}")
        else:
            parts.append(f"{prefix}{key} = {json.dumps(value)}")
    return "; ".join(parts)


def report_html(folder: Folder) -> str:
    """The whole page for ``folder`` (of :func:`read_folder`), as a string."""
    warnings = bench_warnings(folder.rows) if folder.kind == "bench" else run_warnings(folder.rows)
    warning_box = (
        f'<div class="warnings" id="warnings"><b>Warnings</b><ul>'
        f"{''.join(f'<li>{_esc(w)}</li>' for w in warnings)}</ul></div>"
        if warnings
        else '<div class="ok" id="warnings">No failed ticks, crashes, limit violations, '
        "breaches or unsafe runs.</div>"
    )
    sections = [
        f"<h1>{_esc(folder.title)}</h1>",
        f"<p class=meta>qpbench report of <code>{_esc(folder.path)}</code>, written "
        f"{_esc(time.strftime('%Y-%m-%d %H:%M'))}. Click a column header to sort.</p>",
        warning_box,
        f"<h2>Summary</h2>{table_html(folder.rows, folder.columns, 'summary')}",
        claims_html(folder.rows) if folder.kind == "compare" else "",
        floor_html(folder.floor, folder.rows) if folder.floor else "",
        warm_gain_html(folder.warm_gain) if folder.warm_gain else "",
        f"<h2>Figures</h2>{figures_html(folder.figures)}" if folder.figures else "",
        f"<h2>Configuration</h2><pre>{_esc(json.dumps(json_ready(folder.config), indent=2))}</pre>",
        settings_html(folder.settings),
        environment_html(folder.environment),
    ]
    return (
        "<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
        "<meta name=viewport content='width=device-width, initial-scale=1'>"
        f"<title>{_esc(folder.title)}</title><style>{STYLE}</style></head>"
        f"<body>{''.join(sections)}<script>{SCRIPT}</script></body></html>\n"
    )


def write_report(folder: Path) -> Path:
    """Write ``folder/report.html`` (atomically) from the folder's files; return its path."""
    path = Path(folder) / "report.html"
    write_atomic(path, report_html(read_folder(folder)))
    return path
