"""What a user reads: tables, figures, report.html, the sweep and stress reports, videos.

It reads result folders (:mod:`qpbench.experiments`) and renders them:
:mod:`.results` (summary files and the table columns), :mod:`.html`
(``report.html``), :mod:`.figures` (the paper's figures, latency, Pareto,
stress; :mod:`.axes` decides log or linear and explains empty panels,
:mod:`.labels` places labels), :mod:`.sweep_stats` (a sweep's table and verdicts),
:mod:`.sweep_report` (its report and figures), :mod:`.notices` (the warnings of a
folder's runs, for the terminal and report.html), :mod:`.video`.

Layer: above :mod:`qpbench.experiments`; only :mod:`qpbench.cli` is above it.
"""
