"""The shipped scenarios (``*.toml``, ``docs/scenarios.md``) and robots (``robots/``), installed as ``qpbench.problems``."""
