"""Where the shipped scenarios and robots are: the package ``qpbench.problems``.

``problems/`` at the repository root is installed as ``qpbench.problems``
(``[tool.setuptools.package-dir]`` in ``pyproject.toml``; an editable install
maps it the same way), so one lookup serves a wheel and a checkout.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def problems_dir() -> Path:
    """Folder holding the scenario files (``*.toml``) and ``robots/``."""
    return Path(str(files("qpbench.problems")))
