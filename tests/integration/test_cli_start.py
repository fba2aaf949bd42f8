"""Fast start (issue 24.3): ``qpbench --help`` and ``qpbench list`` import no heavy library.

They read the options' choices from the light catalogs (``qpbench.*.catalog``),
the scenario descriptions from the TOML files and the backends' availability
from their modules' declarations (``KIND``, ``REQUIRES``) with
``importlib.util.find_spec``.  The catalogs must agree with the heavy sources
of truth: the plants, the registry (which imports every solver module), the
stress suite.
"""

from __future__ import annotations

import ast
import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path

import pytest

import qpbench
from qpbench.backends import catalog as backends_catalog
from qpbench.backends.registry import PACKAGE
from qpbench.model import catalog as model_catalog

#: Libraries the light commands must not import.
HEAVY = (
    "casadi",
    "mujoco",
    "matplotlib",
    "pinocchio",
    "scipy.interpolate",
    "scipy.linalg",
    "qpsolvers",
    "daqp",
    "osqp",
    "clarabel",
    "proxsuite",
    "piqp",
    "quadprog",
    "dask",
    "qpbench.solvers",
)

#: Runs the CLI in this interpreter, then prints which of HEAVY it imported (as JSON).
PROBE = """
import json, sys
from qpbench.cli import main
heavy = json.loads(sys.argv[1])
sys.argv = ["qpbench", *sys.argv[2:]]
try:
    main()
except SystemExit:
    pass
print(json.dumps(sorted(m for m in heavy if m in sys.modules)), file=sys.stderr)
"""


@pytest.mark.parametrize("args", [["--help"], ["list"], ["compare", "--help"], ["run", "-h"]])
def test_help_and_list_import_no_solver_casadi_mujoco_or_matplotlib(tmp_path, args):
    done = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(HEAVY), *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "qpbench" in done.stdout or "backends" in done.stdout
    assert json.loads(done.stderr.strip().splitlines()[-1]) == []


def test_the_light_catalogs_agree_with_the_heavy_sources():
    from qpbench.backends.base import KINDS, PRESETS
    from qpbench.experiments import catalog, stress
    from qpbench.model.scenario import FORMULATIONS, SCHEMA
    from qpbench.sim.catalog import PLANT_NAMES
    from qpbench.sim.plants import PLANTS

    assert PLANT_NAMES == tuple(PLANTS)
    assert SCHEMA[""]["formulation"].choices == FORMULATIONS == model_catalog.FORMULATIONS
    assert (KINDS, PRESETS) == (backends_catalog.KINDS, backends_catalog.PRESETS)
    assert stress.STRESS_SCENARIOS == catalog.STRESS_SCENARIOS
    assert set(catalog.STRESS_SCENARIOS) <= set(qpbench.list_problems())


def test_the_listing_agrees_with_discovery():
    """Every backend discovery finds is listed, under its kind; nothing else is listed."""
    registry = qpbench.registry()
    found = backends_catalog.listing()
    assert found.kinds == {name: f.kind for name, f in registry.available.items()}
    assert found.aliases == registry.aliases
    assert set(found.unavailable) <= set(registry.unavailable)


def test_every_qpsolvers_solver_found_here_has_its_library_declared():
    """qpsolvers' own list here agrees with the find_spec of the libraries REQUIRES names."""
    import qpsolvers

    source = Path(sys.modules[f"{PACKAGE}.qpsolvers_backends"].__file__ or "")
    requires = next(
        ast.literal_eval(node.value)
        for node in ast.parse(source.read_text()).body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "REQUIRES"
    )
    listed = {
        name.partition(":")[2]
        for name, libraries in requires.items()
        if backends_catalog.missing(libraries) is None
    }
    assert listed == set(qpsolvers.available_solvers)


def test_a_description_is_read_without_loading_and_a_broken_file_is_named(monkeypatch, tmp_path):
    assert (
        model_catalog.description("sinusoid")
        == qpbench.load_problem("sinusoid").sections.description
    )
    (tmp_path / "broken.toml").write_text("description = [")
    monkeypatch.setattr(model_catalog, "problems_dir", lambda: tmp_path)
    with pytest.raises(ValueError, match="broken.toml: not valid TOML"):
        model_catalog.description("broken")


def test_an_entry_point_plugin_is_listed_from_its_declaration(monkeypatch, tmp_path):
    """A third-party module: its KIND and REQUIRES read from its source; a missing one named."""
    package = tmp_path / "qpbench_listing_plugin"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "plugin.py").write_text(
        'PROVIDES = ("my-qp",)\nKIND = "native"\nREQUIRES = ("no_such_library_here",)\n'
        'raise ImportError("never imported by the listing")\n'
    )
    (package / "other.py").write_text('PROVIDES = ("my-nn",)\nKIND = "neural"\nREQUIRES = ()\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    points = [
        importlib.metadata.EntryPoint("my-qp", "qpbench_listing_plugin.plugin", "qpbench.backends"),
        importlib.metadata.EntryPoint("my-nn", "qpbench_listing_plugin.other", "qpbench.backends"),
        importlib.metadata.EntryPoint("gone", "not_installed_package.mod", "qpbench.backends"),
    ]
    monkeypatch.setattr(backends_catalog.importlib.metadata, "entry_points", lambda group: points)
    found = backends_catalog.listing()
    assert found.kinds["my-nn"] == "neural" and "my-qp" not in found.kinds
    assert "no module named 'no_such_library_here'" in found.unavailable["my-qp"]
    assert "no module named 'not_installed_package'" in found.unavailable["gone"]
    assert "qpbench_listing_plugin.plugin" not in sys.modules
