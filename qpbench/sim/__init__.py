"""The closed loop: plants, one run of a backend on a problem, and its metrics and safety verdict.

:mod:`.plant` (MuJoCo's dynamic plant, the kinematic plant, the stiff plant),
:mod:`.harness` (the loop of ``qpbench.run``: state, backend, plant, per-tick
series, then the metrics of ``docs/harness.md``), :mod:`.safety` (the safety
keys, whose fault a breach is, the warnings a user must read).

Layer: above :mod:`qpbench.backends`; imports backends, model and common.
"""
