"""The repository's layout rules (issue 22), checked on the source tree.

- no module of ``qpbench/`` or ``solvers/`` is over :data:`MAX_LINES` lines
  (the modules of :data:`OVER_LIMIT` excepted until they are split);
- no ``sys.modules[...] = ...`` outside ``tests/`` (module-level state);
- no plugin of ``solvers/`` imports another plugin (``docs/adding-a-backend.md``);
- every package ``__init__.py`` of ``qpbench``, ``solvers/``, ``problems/`` has a docstring.

Each rule is a function over source text or files, tested on a breaking
example first, so that a rule that cannot fail is caught too.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: The folders of the modules of the installed package ``qpbench`` (solvers/ is
#: ``qpbench.solvers``).
PACKAGE_FOLDERS = ("qpbench", "solvers")
#: The folders of its packages (problems/ is ``qpbench.problems``, data and robot generators).
INSTALLED_FOLDERS = (*PACKAGE_FOLDERS, "problems")
#: What the layout checks leave out when they walk the repository.
SKIPPED_FOLDERS = {"tests", "build", "dist", "__pycache__"}
MAX_LINES = 400
#: Modules over :data:`MAX_LINES` lines when the rule was introduced, to be split by their
#: owners; an entry that is no longer over the limit must be removed (the test says so).
OVER_LIMIT: frozenset[str] = frozenset()


def package_modules() -> list[Path]:
    """Every ``.py`` file of :data:`PACKAGE_FOLDERS`."""
    return sorted(path for folder in PACKAGE_FOLDERS for path in (ROOT / folder).rglob("*.py"))


def repository_sources(root: Path = ROOT) -> list[Path]:
    """Every ``.py`` file of the repository outside ``tests/``, hidden folders and build output."""
    found = []
    for folder, subfolders, names in os.walk(root):
        subfolders[:] = [
            s
            for s in subfolders
            if s not in SKIPPED_FOLDERS and not s.startswith(".") and not s.endswith(".egg-info")
        ]
        found += [Path(folder) / name for name in names if name.endswith(".py")]
    return sorted(found)


def relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def line_count(text: str) -> int:
    return len(text.splitlines())


def sys_modules_assignments(source: str) -> list[int]:
    """Line numbers of the assignments to an item of ``sys.modules`` in ``source``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets = [node.target]
        else:
            continue
        for target in targets:
            for item in ast.walk(target):
                if (
                    isinstance(item, ast.Subscript)
                    and isinstance(item.value, ast.Attribute)
                    and item.value.attr == "modules"
                    and isinstance(item.value.value, ast.Name)
                    and item.value.value.id == "sys"
                ):
                    lines.append(node.lineno)
    return lines


def imported_plugins(source: str, plugins: set[str]) -> set[str]:
    """The stems of ``plugins`` (modules of ``solvers/``) that ``source`` imports.

    Absolute imports through ``qpbench.solvers`` (or ``solvers``) and relative ones.
    """
    found = set()
    packages = ("qpbench.solvers", "solvers")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: inside solvers/, its package is the plugins'
                base = "qpbench.solvers" + (f".{base}" if base else "")
            modules = [base] + [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        for module in modules:
            for package in packages:
                stem = module.removeprefix(package + ".").partition(".")[0]
                if module.startswith(package + ".") and stem in plugins:
                    found.add(stem)
    return found


# ------------------------------------------------------------------ the rules can fail


def test_the_rules_catch_what_they_forbid():
    assert line_count("a\n" * (MAX_LINES + 1)) > MAX_LINES
    source = "import sys\nsys.modules['osqp'] = None\nx = sys.modules['os']\n"
    assert sys_modules_assignments(source) == [2]
    assert sys_modules_assignments("import sys\nsys.modules['a'], y = None, 1\n") == [2]
    plugins = {"daqp_native", "lex", "rnn"}
    assert imported_plugins("from qpbench.solvers.daqp_native import X\n", plugins) == {
        "daqp_native"
    }
    assert imported_plugins("import qpbench.solvers.lex as lex\n", plugins) == {"lex"}
    assert imported_plugins("from qpbench.solvers import rnn\n", plugins) == {"rnn"}
    assert imported_plugins("from . import rnn\nfrom .lex import f\n", plugins) == {"rnn", "lex"}
    assert imported_plugins("from qpbench.backends import neural\n", plugins) == set()
    assert ast.get_docstring(ast.parse("x = 1\n")) is None


# ------------------------------------------------------------------ the repository


def test_no_module_is_over_the_line_limit():
    over = {
        relative(path): count
        for path in package_modules()
        if (count := line_count(path.read_text())) > MAX_LINES
    }
    new = {name: count for name, count in over.items() if name not in OVER_LIMIT}
    assert not new, f"modules over {MAX_LINES} lines (split them): {new}"
    stale = sorted(OVER_LIMIT - set(over))
    assert not stale, f"no longer over {MAX_LINES} lines, remove from OVER_LIMIT: {stale}"


def test_sys_modules_is_assigned_only_in_tests():
    offending = [
        f"{relative(path)}:{line}"
        for path in repository_sources()
        for line in sys_modules_assignments(path.read_text())
    ]
    assert not offending, f"sys.modules[...] assigned outside tests/: {offending}"


@pytest.mark.parametrize(
    "plugin",
    sorted(p.stem for p in (ROOT / "solvers").glob("*.py") if p.name != "__init__.py"),
)
def test_no_plugin_imports_another(plugin):
    plugins = {p.stem for p in (ROOT / "solvers").glob("*.py") if p.name != "__init__.py"}
    path = ROOT / "solvers" / f"{plugin}.py"
    others = imported_plugins(path.read_text(), plugins) - {plugin}
    assert not others, f"{relative(path)} imports the plugins {sorted(others)}"


def test_every_package_init_has_a_docstring():
    inits = sorted(
        path for folder in INSTALLED_FOLDERS for path in (ROOT / folder).rglob("__init__.py")
    )
    assert {"qpbench/__init__.py", "solvers/__init__.py"} <= {relative(p) for p in inits}
    missing = [relative(p) for p in inits if not ast.get_docstring(ast.parse(p.read_text()))]
    assert not missing, f"package __init__.py without a docstring: {missing}"
