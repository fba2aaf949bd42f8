"""Discovery of backends: one module per file in ``solvers/`` (benchopt-style).

A solver module declares, at its top level and as literals, what it provides::

    PROVIDES = ("osqp-native",)                   # backend names; a pattern such as "qpsolvers:*"
    may stand for many
    ALIASES = {"osqp": "qpsolvers:osqp"}          # optional: other names of backends it provides

and defines ``BACKENDS``, a mapping from backend name to a
:class:`~qpbench.backends.base.Backend` subclass (or any callable taking the
settings and returning a backend), whose names must match ``PROVIDES``.
Discovery reads ``PROVIDES`` and ``ALIASES`` from the source (``ast``) before
importing the module, so a module whose import fails (typically because the
solver's package is missing) is reported unavailable *under its backend
names*, with the reason, and never crashes discovery.  A module may also
define ``MISSING``, backend name -> reason, for declared backends it cannot
provide here (``solvers/qpsolvers_backends.py``: a solver qpsolvers cannot
import).  A backend name (or alias) defined twice is a :class:`RegistryError`.

Backends built on other backends (``solvers/lex.py``: ``lex:NAME`` runs QP
backend NAME) are made by a module-level function
``factory_for(name, registry) -> factory`` for any name that matches one of
the module's ``PROVIDES`` patterns: :meth:`Registry.resolve` and
:meth:`Registry.factory` call it for such a name that is not listed (the
factory's ``name`` is the name it resolves to; a ``ValueError`` from it is
the user's error), and a name that ``BACKENDS`` maps to ``None`` is made by
it once every module is imported (a ``ValueError`` then makes the name
unavailable, with the message as the reason).

``solvers/`` is installed as the package ``qpbench.solvers``
(``pyproject.toml``; an editable install maps it the same way).  What solver
modules share lives in :mod:`qpbench.backends` (:mod:`~qpbench.backends.solution`,
:mod:`~qpbench.backends.persistent`, :mod:`~qpbench.backends.sparsity`,
:mod:`~qpbench.backends.presets`, :mod:`~qpbench.backends.neural`, ...), never in
another plugin: a plugin reaches another backend by name (:func:`backend`).

**Third-party backends** come from other distributions through the entry
point group :data:`ENTRY_POINTS` (``docs/adding-a-backend.md``): an entry
point's name is a backend name (or pattern) and its value a module written as
a solver module above, e.g. ``my-qp = "my_package.qpbench_plugin"``.  The
entry point's name stands for the module's declaration until it is imported,
so a plugin whose import fails is unavailable under that name, with the reason.
"""

from __future__ import annotations

import ast
import fnmatch
import importlib
import importlib.metadata
from dataclasses import dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, Callable, Union

if TYPE_CHECKING:
    from qpbench.backends.base import Backend

Factory = type["Backend"]
#: ``factory_for(name, registry)`` of a solver module: the factory of a backend ``name`` made on
#: demand.
Maker = Callable[[str, "Registry"], Factory]
PACKAGE = "qpbench.solvers"
#: The entry point group of third-party backends.
ENTRY_POINTS = "qpbench.backends"


class RegistryError(ValueError):
    """A solver module is inconsistent.

    An undeclared backend, a name defined twice, an unreadable ``PROVIDES``.
    """


#: What a module's ``REQUIRES`` says: libraries of every backend, or per backend it lists.
Requires = Union[tuple[str, ...], dict[str, tuple[str, ...]]]
#: The literals :func:`declaration` reads.
DECLARED = ("PROVIDES", "ALIASES", "KIND", "REQUIRES")


@dataclass(frozen=True)
class Declaration:
    """What a solver module says it provides (read from its source, not imported)."""

    module: str
    provides: tuple[str, ...]
    aliases: dict[str, str] = field(default_factory=dict)
    #: ``KIND``: the kind of its backends, for ``qpbench list`` (:mod:`qpbench.backends.catalog`).
    kind: str = "other"
    #: ``REQUIRES``: the libraries its backends need, for ``qpbench list``.
    requires: Requires = ()

    def covers(self, name: str) -> bool:
        """Whether ``name`` is one of the declared names or matches a declared pattern."""
        return any(fnmatch.fnmatchcase(name, pattern) for pattern in self.provides)


@dataclass(frozen=True)
class Registry:
    """Backends found in ``solvers/``: the available ones, why the others are not, and the aliases.

    ``unavailable`` maps a backend name (or a declared pattern such as
    ``qpsolvers:*``) to the reason; ``aliases`` maps another name to the
    backend it stands for (``osqp`` -> ``qpsolvers:osqp``).
    """

    available: dict[str, Factory]
    unavailable: dict[str, str]
    aliases: dict[str, str] = field(default_factory=dict)
    #: ``pattern -> factory_for`` of the modules that make backends on demand (see the module
    #: docstring).
    makers: dict[str, Maker] = field(default_factory=dict)
    _made: dict[str, Factory] = field(default_factory=dict, repr=False, compare=False)

    def names(self) -> list[str]:
        """Available backend names (not aliases), in discovery order."""
        return list(self.available)

    def resolve(self, name: str) -> str:
        """The backend name ``name`` stands for (itself, or an alias's target).

        ``ValueError`` if unavailable.
        """
        return self._lookup(name)[0]

    def _lookup(self, name: str) -> tuple[str, Factory]:
        """The backend name ``name`` stands for and its factory.

        The factory is listed, or made by a module's ``factory_for``.
        """
        target = self.aliases.get(name, name)
        if target in self.available:
            return target, self.available[target]
        if target in self._made:
            return self._made[target].name, self._made[target]
        maker = next(
            (m for pattern, m in self.makers.items() if fnmatch.fnmatchcase(target, pattern)), None
        )
        if maker is not None and target not in self.unavailable:
            factory = self._made[target] = maker(target, self)
            return factory.name, factory
        label = f"{name!r} ({target})" if target != name else repr(name)
        reason = self.reason(target)
        if reason:
            raise ValueError(f"backend {label} is unavailable: {reason}")
        raise ValueError(f"unknown backend {label}; available: {', '.join(self.names())}")

    def reason(self, name: str) -> str | None:
        """Why backend ``name`` is unavailable here, if a module declares it; None otherwise."""
        if name in self.unavailable:
            return self.unavailable[name]
        for pattern, why in self.unavailable.items():
            if fnmatch.fnmatchcase(name, pattern):
                return why
        return None

    def factory(self, name: str) -> Factory:
        """The factory of backend ``name`` (or of the backend an alias stands for)."""
        return self._lookup(name)[1]

    def refusal(self, name: str, formulation: str) -> str:
        """Why backend ``name`` refuses ``formulation`` by default (``Backend.refusal``), or ``""``.

        ``""`` too for a plain factory, which declares no refusal.
        """
        refuses = getattr(self.factory(name), "refusal", None)
        return refuses(formulation) if refuses is not None else ""


def declaration(path: Path) -> Declaration:
    """``PROVIDES`` and ``ALIASES`` of the solver module at ``path``.

    Read from its source (no import).
    """
    values: dict[str, Any] = {}
    for node in ast.parse(path.read_text(), filename=str(path)).body:
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AnnAssign):
            targets = [node.target]
        else:
            continue
        for target in targets:
            if isinstance(target, ast.Name) and target.id in DECLARED and node.value is not None:
                try:
                    values[target.id] = ast.literal_eval(node.value)
                except ValueError:
                    raise RegistryError(
                        f"{path}: {target.id} must be a literal (discovery reads it without "
                        "importing)"
                    ) from None
    provides, aliases = values.get("PROVIDES"), values.get("ALIASES", {})
    if not (isinstance(provides, tuple) and provides and all(isinstance(n, str) for n in provides)):
        raise RegistryError(
            f"{path}: PROVIDES must be a non-empty tuple of backend names, e.g. PROVIDES = "
            "('my-solver',)"
        )
    if not (
        isinstance(aliases, dict)
        and all(isinstance(k, str) and isinstance(v, str) for k, v in aliases.items())
    ):
        raise RegistryError(
            f"{path}: ALIASES must be a dict of names, e.g. ALIASES = {{'osqp': 'qpsolvers:osqp'}}"
        )
    return Declaration(
        path.name, provides, aliases, values.get("KIND", "other"), _requires(values, path)
    )


def _requires(values: dict[str, Any], path: Path) -> Requires:
    """The ``REQUIRES`` of ``values``: a tuple of names, or a dict of such tuples."""
    requires = values.get("REQUIRES", ())
    tuples = requires.values() if isinstance(requires, dict) else [requires]
    if not all(isinstance(t, tuple) and all(isinstance(n, str) for n in t) for t in tuples):
        raise RegistryError(
            f"{path}: REQUIRES must be a tuple of module names, or a dict of backend name -> "
            "tuple, e.g. REQUIRES = ('osqp',)"
        )
    return requires


@dataclass(frozen=True)
class Source:
    """A module to import for backends.

    Its declaration (read before importing) and how to import it.
    """

    declaration: Declaration
    load: Callable[[], ModuleType]


def folder_sources(folder: Path, package: str) -> list[Source]:
    """The modules ``folder/*.py`` (except ``_*.py``) of the importable package ``package``."""
    paths = [path for path in sorted(Path(folder).glob("*.py")) if not path.name.startswith("_")]
    return [
        Source(declaration(path), partial(importlib.import_module, f"{package}.{path.stem}"))
        for path in paths
    ]


def entry_point_sources(group: str = ENTRY_POINTS) -> list[Source]:
    """The modules of the entry points of ``group`` installed here.

    Each declared by its entry point's name.
    """
    return [
        Source(Declaration(f"{ep.value} (entry point {ep.name!r})", (ep.name,)), ep.load)
        for ep in importlib.metadata.entry_points(group=group)
    ]


def loaded_declaration(source: Source, module: ModuleType) -> Declaration:
    """What an imported module provides: its ``PROVIDES`` and ``ALIASES``.

    They cover its declared names.
    """
    declared = source.declaration
    provides, aliases = (
        getattr(module, "PROVIDES", declared.provides),
        getattr(module, "ALIASES", declared.aliases),
    )
    loaded = Declaration(declared.module, tuple(provides), dict(aliases))
    missing = [name for name in declared.provides if name not in loaded.provides]
    if missing:
        raise RegistryError(
            f"{declared.module}: declares {missing[0]!r}, which its PROVIDES {loaded.provides} "
            "lacks"
        )
    return loaded


def discover_folder(folder: Path, package: str) -> Registry:
    """Read and import every ``folder/*.py`` as ``package.<stem>``; collect the backends.

    Files ``_*.py`` are left out.

    ``package`` must be importable (``qpbench.solvers``, or a test's folder on ``sys.path``).
    """
    return discover_sources(folder_sources(folder, package))


def discover_sources(sources: list[Source]) -> Registry:
    """Import every source and collect its backends.

    A failed import: its declared names are unavailable.
    """
    _check_unique([source.declaration for source in sources])
    available: dict[str, Factory] = {}
    unavailable: dict[str, str] = {}
    aliases = {
        alias: target for source in sources for alias, target in source.declaration.aliases.items()
    }
    origin: dict[str, str] = {}
    makers: dict[str, Maker] = {}
    deferred: list[str] = []
    for source in sources:
        try:
            module = source.load()
        except ImportError as exc:
            for name in source.declaration.provides:
                unavailable[name] = f"missing dependency: {exc} ({source.declaration.module})"
            continue
        decl = loaded_declaration(source, module)
        aliases.update(decl.aliases)
        for name, why in getattr(module, "MISSING", {}).items():
            unavailable[name] = why
        defined = getattr(module, "BACKENDS", {})
        maker = getattr(module, "factory_for", None)
        if maker is not None:
            makers.update({pattern: maker for pattern in decl.provides if _is_pattern(pattern)})
        for name, factory in defined.items():
            if not decl.covers(name):
                raise RegistryError(
                    f"{decl.module}: backend {name!r} is not declared in its PROVIDES "
                    f"{decl.provides}"
                )
            if name in available or name in deferred:
                raise RegistryError(
                    f"backend {name!r} is defined twice: in {origin[name]} and {decl.module}"
                )
            if factory is None and maker is None:
                raise RegistryError(
                    f"{decl.module}: backend {name!r} is None in BACKENDS but the module has no "
                    "factory_for"
                )
            origin[name] = decl.module
            if factory is None:
                deferred.append(name)
            else:
                available[name] = factory
        for name in decl.provides:
            if name not in defined and name not in unavailable and not _is_pattern(name):
                unavailable[name] = (
                    f"{decl.module} declares it in PROVIDES but its BACKENDS has no such backend"
                )
    clash = sorted(set(aliases) & {*available, *deferred})
    if clash:
        raise RegistryError(
            f"{clash[0]!r} is both a backend and an alias (of {aliases[clash[0]]!r})"
        )
    registry = Registry(
        available=available, unavailable=unavailable, aliases=aliases, makers=makers
    )
    for name in deferred:  # made once every module is imported: they may build on any other backend
        try:
            available[name] = registry.factory(name)
        except ValueError as exc:
            unavailable[name] = str(exc)
    return registry


def _is_pattern(name: str) -> bool:
    return any(c in name for c in "*?[")


def _check_unique(declarations: list[Declaration]) -> None:
    """A name declared (as a backend or an alias) by two modules is an error naming both."""
    seen: dict[str, str] = {}
    for decl in declarations:
        for name in (*decl.provides, *decl.aliases):
            if name in seen:
                raise RegistryError(
                    f"backend {name!r} is defined twice: in {seen[name]} and {decl.module}"
                )
            seen[name] = decl.module


@lru_cache(maxsize=1)
def discover() -> Registry:
    """The backends of ``qpbench.solvers`` and of the installed entry points, once per process.

    ``qpbench.solvers`` is ``solvers/``.
    """
    package = importlib.import_module(PACKAGE)
    folder = Path(next(iter(package.__path__)))
    return discover_sources([*folder_sources(folder, PACKAGE), *entry_point_sources()])


def registry() -> Registry:
    """The backends available here, and why the others are not (``qpbench.registry()``)."""
    return discover()


def backend(name: str, **settings: Any) -> Backend:
    """Create backend ``name`` (or an alias of it) with ``settings``.

    A clear ``ValueError`` for a bad name.
    """
    return discover().factory(name)(**settings)
