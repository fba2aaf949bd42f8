"""Many runs: compare, sweep, stress, bench and perf, and the result folders they fill.

Every experiment turns its work into tasks of closed-loop runs (or solves)
and records each finished one atomically in its result folder, so that an
interrupted one resumes.  :mod:`.compare` (backends on one scenario),
:mod:`.sweep` (backends from seeded starts, on Dask), :mod:`.stress` (every
stress scenario in every formulation) and :mod:`.floor` (what the plant
allows), :mod:`.bench` (solves of single instances, qpbenchmark's way),
:mod:`.perf` (the time of a control tick, piece by piece).

Layer: above :mod:`qpbench.sim`; imports sim, backends, model and common, never the report.
"""
