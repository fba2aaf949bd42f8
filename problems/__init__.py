"""The shipped scenarios and robots, installed as ``qpbench.problems``.

Scenarios: ``*.toml`` (``docs/scenarios.md``); robots: ``robots/``.
"""
