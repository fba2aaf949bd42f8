"""The parts of ``report.html``: tables, the claims, the floors, figures, the machine, settings.

Each function returns an HTML fragment of what it is given; :mod:`qpbench.report.html` reads a
result folder and puts the page together.
"""

from __future__ import annotations
import base64
import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from qpbench.report.claims import CLAIM_RTOL, Verdict, check_claims, vprnn_row
from qpbench.report.tables import flagged, format_cell, table_cell
from qpbench.common.verdicts import agreement_word
from qpbench.experiments.environment import cpu_model, environment  # noqa: F401 - re-exported for the page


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
    "sweep_success.png": (
        "Share of each backend's starts that converged, were safe, were safe past their start, "
        "had no failed tick and did not push the shaft further off the trocar."
    ),
    "sweep_convergence_cdf.png": (
        "Convergence time over all runs (tip and RCM errors below 1 mm to the end); the curve "
        "ends at the share that converged."
    ),
    "sweep_errors.png": (
        "Distributions of the tip and RCM maxima over all runs and of the steady RMS errors "
        "over the converged ones; the RCM maximum is the start's offset where it never grew."
    ),
    "sweep_start.png": (
        "Convergence time against the start's tip error; runs that did not converge on the "
        "top line."
    ),
}
#: Captions of an instance benchmark's figures, where its file names are a comparison's too.
BENCH_CAPTIONS = {
    "pareto.png": (
        "Accuracy (primal residual and qdot error p95 against the reference) against the median "
        "runtime of the successful solves, per backend and preset, one column per formulation."
    ),
}


def esc(value: Any) -> str:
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
    head = "".join(f"<th>{esc(title)}</th>" for _, title, _ in columns)
    body = []
    for r in rows:
        bad = r.get("error") or r.get("failures") or r.get("safe") is False or r.get("held_ticks")
        cells = "".join(
            f'<td data-v="{esc(_sort_value(r.get(k)))}"'
            f"{' class=flag' if flagged(r, k) else ''}>"
            f"{esc(table_cell(r, k, fmt))}</td>"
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
        f'<td class="{word.replace(" ", "-")}" data-v="{word}" title="{esc(verdict.detail)}">'
        f"{word} <small>{esc(verdict.reason)}</small></td>"
    )


def _claim_count(text: str, verdicts: Sequence[Verdict]) -> str:
    """``<li>`` of one claim: agree for how many of the backends judged, why the others are not."""
    judged = [v for v in verdicts if v.judged]
    reasons = sorted({v.reason for v in verdicts if not v.judged})
    skipped = len(verdicts) - len(judged)
    why = f"; not judged for {skipped} ({esc('; '.join(reasons))})" if skipped else ""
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
        f"VPRNN is <code>{esc(vprnn['backend'])}</code>, compared with each other backend "
        f"(metrics equal within {CLAIM_RTOL:.0%} count as not better)"
        if vprnn
        else "no VPRNN run in this folder: the VPRNN claims are not checked"
    )
    head = (
        "<tr><th>backend</th><th>tip max &le; 5 mm</th><th>RCM max &le; 15 mm</th>"
        "<th>VPRNN better (tip RMS, RCM RMS, mean mu)</th><th>VPRNN converges faster</th></tr>"
    )
    body = "".join(
        f"<tr><td data-v='{esc(c['backend'])}'>{esc(c['backend'])}</td>"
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
        + "".join(f"<th>RCM max [mm]: {esc(t)}</th>" for _, t in FLOOR_COLUMNS)
        + "<th>why</th></tr>"
    )
    body = "".join(_floor_row(name, run) for name, run in runs.items())
    note = (
        f"<p class=warnings>Stale for {esc(', '.join(stale))}: the runs changed after the "
        "floors were computed; rerun <code>qpbench stress</code>.</p>"
        if stale
        else ""
    )
    stiff = summary.get("stiff") or {}
    kp = f"{max(stiff['kp']):g} Nm/rad" if stiff.get("kp") else "stiffer"
    return (
        f"<h2 id=floor>Plant or controller: {esc(summary.get('label', '?'))}</h2>"
        f"<p>{esc(summary.get('headline', ''))}</p>"
        "<p class=meta>An unsafe run is the controller's when the controller is unsafe on "
        "the kinematic plant too (perfect tracking of its own commands), the plant's when it "
        "is safe there. Open loop: the kinematic run's commands replayed on the plant; stiff: "
        f"{esc(kp)} joints (docs/harness.md, <i>Plant floors</i>).</p>{note}"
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
        f'<td data-v="{esc(_sort_value(v))}">{esc(format_cell(v, "{:.3g}"))}</td>' for v in values
    )
    return (
        f"<tr{' class=bad' if verdict in ('controller', 'plant') else ''}>"
        f"<td data-v='{esc(name)}'>{esc(name)}</td>"
        f"<td data-v='{esc(verdict or '')}'>{esc(verdict or '-')}</td>{cells}"
        f"<td style='text-align:left'>{esc(run.get('reason', ''))}</td></tr>"
    )


def figures_html(figures: Sequence[Path], captions: Mapping[str, str] | None = None) -> str:
    """Every figure as an ``<img>`` with a base64 PNG data URI and its caption.

    ``captions`` before :data:`CAPTIONS`, by file name.
    """
    parts = []
    for path in figures:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        caption = {**CAPTIONS, **(captions or {})}.get(path.name, path.name)
        parts.append(
            f'<figure id="{esc(path.stem)}"><img alt="{esc(path.name)}" '
            f'src="data:image/png;base64,{data}">'
            f"<figcaption><code>{esc(path.name)}</code>: {esc(caption)}</figcaption></figure>"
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
        f"<tr><td>{esc(name)}</td><td>{esc(version or 'not installed')}</td></tr>"
        for name, version in env.get("packages", {}).items()
    )
    return (
        f"<h2>Environment</h2><p class=meta>{origin}, {esc(env.get('recorded', ''))}</p>"
        f"<p>{esc(env.get('python'))} on {esc(env.get('platform'))}; "
        f"CPU: {esc(env.get('cpu'))}, {esc(env.get('cpu_count'))} logical cores.</p>"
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
        f"<tr><td>{esc(label)}</td><td>{esc(_machine_value(env, key))}</td></tr>"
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
        f"<tr><td data-v='{esc(name)}'>{esc(name)}</td>"
        f"<td data-v='{esc(values.get('preset', ''))}'>{esc(values.get('preset', '-'))}</td>"
        f"<td data-v='{esc(values.get('accuracy', ''))}'>{esc(values.get('accuracy', '-'))}</td>"
        f"<td style='text-align:left'>{esc(settings_text(values))}</td></tr>"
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
