"""What ``qpbench list`` shows of the backends, read without importing a solver library.

Each solver module declares, as literals that discovery reads from its source
(:func:`qpbench.backends.registry.declaration`), its ``KIND`` and the
libraries it needs, ``REQUIRES``: a tuple for every backend it declares, or,
for a module of patterns (``qpsolvers:*``, ``lex:*``), a dict from each backend
it may list to its libraries (one whose library is missing is left out, as
qpsolvers leaves out the solvers it cannot import, unless an alias names it).
:func:`listing` looks each library up with :func:`importlib.util.find_spec`
(nothing is imported), so ``qpbench list`` starts in a fraction of a second;
``tests/integration/test_cli_start.py`` checks that it agrees with discovery, which
imports them.  Also the accuracy presets and the
kinds' titles, for the options of the command line.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
from dataclasses import dataclass
from pathlib import Path

from qpbench.backends.registry import (
    ENTRY_POINTS,
    PACKAGE,
    Declaration,
    declaration,
    folder_sources,
)

#: qpbenchmark-style accuracy presets: absolute tolerance on the residuals.
PRESETS: dict[str, float | None] = {"default": None, "low": 1e-3, "mid": 1e-6, "high": 1e-9}
#: Kinds of backend (``Backend.kind``), in the order and with the titles of ``qpbench list``; a kind
#: not listed here is shown under its own name.
KINDS: dict[str, str] = {
    "qpsolvers": "QP solvers through qpsolvers",
    "native": "native persistent QP solvers",
    "compiled": "compiled control ticks",
    "lexicographic": "strict priorities: QP cascades (lex:NAME), DAQP's hierarchical QP",
    "neural": "neural dynamics",
    "baseline": "baselines",
}


@dataclass(frozen=True)
class Listing:
    """The backends found here (name -> kind, in discovery order), aliases, the others' reasons."""

    kinds: dict[str, str]
    aliases: dict[str, str]
    unavailable: dict[str, str]


def missing(libraries: tuple[str, ...]) -> str | None:
    """The first of ``libraries`` that cannot be found here (top-level names), or None."""
    for library in libraries:
        try:
            if importlib.util.find_spec(library) is None:
                return library
        except (ImportError, ValueError):
            return library
    return None


def listing() -> Listing:
    """The backends of ``qpbench.solvers`` and of the entry points, from their declarations."""
    spec = importlib.util.find_spec(PACKAGE)
    folder = Path(next(iter(spec.submodule_search_locations or [])))  # type: ignore[union-attr]
    found = Listing({}, {}, {})
    for source in folder_sources(folder, PACKAGE):
        _add(source.declaration, found)
    for point in importlib.metadata.entry_points(group=ENTRY_POINTS):
        module = point.value.partition(":")[0]
        lost = missing((module.partition(".")[0],))
        if lost is not None:
            found.unavailable[point.name] = f"missing dependency: no module named {lost!r}"
            continue
        _add(_entry_declaration(point.name, module), found)
    return found


def _add(decl: Declaration, found: Listing) -> None:
    """List the backends of ``decl``: available where their libraries are found."""
    found.aliases.update(decl.aliases)
    listed = isinstance(decl.requires, dict)
    for name, libraries in _required(decl).items():
        lost = missing(libraries)
        if lost is None:
            found.kinds[name] = decl.kind
        elif not listed or name in decl.aliases.values():  # as discovery: qpsolvers' own
            found.unavailable[name] = (
                f"missing dependency: no module named {lost!r} ({decl.module})"
            )


def _entry_declaration(name: str, module: str) -> Declaration:
    """The declaration in the source of an entry point's module; its name alone if unreadable."""
    try:
        spec = importlib.util.find_spec(module)
        return declaration(Path(spec.origin))  # type: ignore[union-attr,arg-type]
    except (ImportError, ValueError, TypeError, AttributeError, OSError, SyntaxError):
        return Declaration(f"{module} (entry point {name!r})", (name,))


def _required(decl: Declaration) -> dict[str, tuple[str, ...]]:
    """Backend name -> the libraries it needs, for each backend ``decl`` lists."""
    if isinstance(decl.requires, dict):
        return dict(decl.requires)
    return {name: decl.requires for name in decl.provides if not _pattern(name)}


def _pattern(name: str) -> bool:
    return any(c in name for c in "*?[")
