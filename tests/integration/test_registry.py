"""Backend discovery, names and settings (issue 14.2 and 14.5).

- a module declares its backend names (``PROVIDES``) where discovery reads
  them without importing it, so a missing dependency is reported under the
  backend's name, with the reason (tested for real: a plugin folder whose
  module imports a missing package, and a subprocess with osqp hidden);
- a backend name defined twice, or not declared, is an error;
- native solver options are validated against the solver's own settings
  when the backend is created;
- ``--preset`` and ``--set`` reach the backends and are recorded;
- every qpsolvers backend is ``qpsolvers:NAME``, with ``osqp``, ``proxsuite``,
  ``clarabel`` as aliases, and ``qpbench list`` groups backends by kind.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys
import textwrap
import uuid

import pytest
from click.testing import CliRunner

import qpbench
from qpbench.backends.base import KINDS, parse_settings
from qpbench.cli import cli
from qpbench.cli.options import parse_solvers
from qpbench.experiments.folders import record_path
from qpbench.backends.registry import RegistryError, declaration, discover_folder

GOOD = """
from qpbench.backends.base import Backend

PROVIDES = ("{name}",)


class Good(Backend):
    name = "{name}"
    kind = "baseline"


BACKENDS = {{"{name}": Good}}
"""


def plugins(tmp_path, files: dict[str, str]):
    """Discover a plugin folder of ``files``.

    An importable package of its own under ``tmp_path``.
    """
    folder = tmp_path / f"qpbench_test_plugins_{uuid.uuid4().hex[:8]}"
    folder.mkdir()
    (folder / "__init__.py").write_text("")
    for name, text in files.items():
        (folder / name).write_text(textwrap.dedent(text))
    if str(tmp_path) not in sys.path:
        sys.path.insert(0, str(tmp_path))
    return discover_folder(folder, folder.name)


def test_a_missing_dependency_is_reported_under_the_backend_names(tmp_path):
    missing = """
    import qpbench_no_such_package  # the solver's package, not installed

    PROVIDES = ("fast-qp", "fast-qp-warm")
    ALIASES = {"fast": "fast-qp"}
    BACKENDS = {}
    """
    registry = plugins(tmp_path, {"fast_qp.py": missing, "good.py": GOOD.format(name="good")})
    assert registry.names() == ["good"]
    for name in ("fast-qp", "fast-qp-warm"):
        assert (
            "missing dependency: No module named 'qpbench_no_such_package' (fast_qp.py)"
            == registry.unavailable[name]
        )
    with pytest.raises(
        ValueError, match="backend 'fast-qp' is unavailable: missing dependency: No module named"
    ):
        registry.resolve("fast-qp")
    with pytest.raises(
        ValueError, match=r"backend 'fast' \(fast-qp\) is unavailable: missing dependency"
    ):
        registry.resolve("fast")
    with pytest.raises(ValueError, match="unknown backend 'slow'; available: good"):
        registry.resolve("slow")


def test_declarations_are_read_without_importing(tmp_path):
    path = tmp_path / "mod.py"
    path.write_text("import no_such_thing\nPROVIDES = ('a', 'b:*')\nALIASES = {'c': 'a'}\n")
    decl = declaration(path)
    assert decl.provides == ("a", "b:*") and decl.aliases == {"c": "a"} and decl.covers("b:x")
    path.write_text("PROVIDES = tuple(['a'])\n")
    with pytest.raises(RegistryError, match="must be a literal"):
        declaration(path)
    path.write_text("BACKENDS = {}\n")
    with pytest.raises(RegistryError, match="PROVIDES must be a non-empty tuple"):
        declaration(path)


def test_a_backend_defined_twice_is_an_error(tmp_path):
    with pytest.raises(RegistryError, match="backend 'twin' is defined twice: in a.py and b.py"):
        plugins(tmp_path, {"a.py": GOOD.format(name="twin"), "b.py": GOOD.format(name="twin")})
    sneaky = GOOD.format(name="other").replace(
        'BACKENDS = {"other": Good}', 'BACKENDS = {"other": Good, "twin": Good}'
    )
    with pytest.raises(RegistryError, match="backend 'twin' is not declared in its PROVIDES"):
        plugins(tmp_path, {"a.py": GOOD.format(name="twin"), "b.py": sneaky})
    aliased = GOOD.format(name="x") + 'ALIASES = {"twin": "x"}\n'
    with pytest.raises(RegistryError, match="backend 'twin' is defined twice"):
        plugins(tmp_path, {"a.py": GOOD.format(name="twin"), "b.py": aliased})


MAKER = """
from qpbench.backends.base import Backend

PROVIDES = ("twice:*",)


def factory_for(name, registry):
    inner = registry.factory(name.removeprefix("twice:"))  # a ValueError here is the user's error
    target = registry.resolve(name.removeprefix("twice:"))
    return type("Twice", (Backend,), {"name": "twice:" + target, "kind": inner.kind})


BACKENDS = {"twice:good": None, "twice:missing": None}
"""


def test_a_module_can_make_backends_on_demand_from_the_others(tmp_path):
    registry = plugins(
        tmp_path,
        {"good.py": GOOD.format(name="good") + 'ALIASES = {"g": "good"}\n', "twice.py": MAKER},
    )
    assert registry.names() == ["good", "twice:good"]  # listed: made once every module was imported
    assert registry.available["twice:good"].name == "twice:good"
    assert registry.unavailable == {
        "twice:missing": "unknown backend 'missing'; available: good, twice:good"
    }
    assert (
        registry.resolve("twice:g") == "twice:good"
        and registry.factory("twice:g")().name == "twice:good"
    )
    with pytest.raises(ValueError, match="unknown backend 'other'"):
        registry.resolve("twice:other")
    with pytest.raises(
        ValueError, match="backend 'twice:missing' is unavailable: unknown backend 'missing'"
    ):
        registry.resolve("twice:missing")
    with pytest.raises(
        RegistryError, match="'twice:x' is None in BACKENDS but the module has no factory_for"
    ):
        plugins(tmp_path, {"t.py": 'PROVIDES = ("twice:*",)\nBACKENDS = {"twice:x": None}\n'})


def test_the_shipped_modules_declare_what_they_define():
    registry = qpbench.registry()
    assert registry.unavailable == {}, registry.unavailable
    assert {
        "rnn",
        "rnn-shared",
        "vprnn",
        "vprnn-paper",
        "nullspace",
        "osqp-native",
        "qpsolvers:osqp",
    } <= set(registry.names())


HIDE_OSQP = """
import sys
sys.modules["osqp"] = None  # as if osqp were not installed
from qpbench.cli import main
sys.argv = ["qpbench", *sys.argv[1:]]
main()
"""


@pytest.mark.parametrize(
    "args,expected",
    [
        (
            ["run", "sinusoid", "--solver", "osqp-native"],
            "backend 'osqp-native' is unavailable: missing dependency: ",
        ),
        (
            ["run", "sinusoid", "--solver", "osqp"],
            "backend 'osqp' (qpsolvers:osqp) is unavailable: qpsolvers finds no solver 'osqp'",
        ),
        (
            ["compare", "sinusoid", "--solvers", "daqp-native,osqp-native"],
            "backend 'osqp-native' is unavailable",
        ),
    ],
)
def test_a_hidden_package_makes_its_backends_unavailable_with_the_reason(tmp_path, args, expected):
    done = subprocess.run(
        [sys.executable, "-c", HIDE_OSQP, *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert (
        done.returncode == 2
        and expected in done.stderr
        and len(done.stderr.strip().splitlines()) == 1
    ), done.stderr
    assert list(tmp_path.iterdir()) == []


def test_list_shows_the_hidden_backends_and_why(tmp_path):
    done = subprocess.run(
        [sys.executable, "-c", HIDE_OSQP, "list"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
        env={"COLUMNS": "250", "PATH": ""},
    )
    assert done.returncode == 0, done.stderr
    unavailable = done.stdout.split("backends unavailable here")[1]
    assert "osqp-native" in unavailable and "no module named 'osqp'" in unavailable
    assert "qpsolvers:osqp" in unavailable and "daqp-native" not in unavailable


# ------------------------------------------------------------------ native solver options
@pytest.mark.parametrize(
    "name,option,known",
    [
        ("osqp-native", "max_itr", "max_iter"),
        ("proxsuite-native", "max_itr", "max_iter"),
        ("clarabel-native", "max_itr", "max_iter"),
        ("daqp-native", "iter_lmt", "iter_limit"),
    ],
)
def test_an_unknown_native_option_is_an_error_naming_it_and_the_known_ones(name, option, known):
    with pytest.raises(
        ValueError,
        match=rf"backend '{name}': unknown solver option\(s\) \['{option}'\]; known: .*{known}",
    ):
        qpbench.backend(name, options={option: 5})


@pytest.mark.parametrize(
    "name,option",
    [
        ("osqp-native", "max_iter"),
        ("proxsuite-native", "max_iter"),
        ("clarabel-native", "max_iter"),
        ("daqp-native", "iter_limit"),
    ],
)
def test_a_native_option_of_the_wrong_type_is_an_error(name, option):
    with pytest.raises(ValueError, match=rf"option {option}='many'"):
        qpbench.backend(name, options={option: "many"})


@pytest.mark.parametrize(
    "name,option",
    [
        ("osqp-native", "max_iter"),
        ("proxsuite-native", "max_iter"),
        ("clarabel-native", "max_iter"),
        ("daqp-native", "iter_limit"),
    ],
)
def test_a_valid_native_option_reaches_the_solver(sinusoid, name, option):
    """One iteration allowed.

    The first (cold) solve of a fresh instance cannot be a converged one.
    """
    inst = sinusoid.instance(sinusoid.q0, 0.3)
    backend = qpbench.backend(name, preset="high", options={option: 1})
    backend.reset(sinusoid, sinusoid.q0)
    assert backend.step(inst, 1e-3).status is not qpbench.Status.SOLVED
    backend = qpbench.backend(name, preset="high")
    backend.reset(sinusoid, sinusoid.q0)
    assert backend.step(inst, 1e-3).status is qpbench.Status.SOLVED


def test_settings_parse_as_toml_json_or_text():
    assert parse_settings(
        [
            "options.max_iter=5",
            "options.rho=0.1",
            "weights=table1",
            "warm_start=true",
            "x=null",
            "beta=1e3",
            'note="a b"',
        ]
    ) == {
        "options": {"max_iter": 5, "rho": 0.1},
        "weights": "table1",
        "warm_start": True,
        "x": None,
        "beta": 1000.0,
        "note": "a b",
    }
    for bad, message in (("nonsense", "expected KEY=VALUE"), ("=1", "expected KEY=VALUE")):
        with pytest.raises(ValueError, match=message):
            parse_settings([bad])
    with pytest.raises(ValueError, match="given twice"):
        parse_settings(["a=1", "a=2"])


def invoke(*args):
    return CliRunner().invoke(cli, list(args))


def test_preset_and_settings_reach_the_backend_and_are_recorded(tmp_path):
    summaries = {}
    for name, extra in (("default", []), ("slow", ["--set", "beta=100", "--set", "substeps=20"])):
        path = tmp_path / f"{name}.json"
        result = invoke(
            "run",
            "sinusoid",
            "--solver",
            "rnn-shared",
            "--plant",
            "kinematic",
            "--duration",
            "0.05",
            "--preset",
            "mid",
            *extra,
            "--json",
            str(path),
        )
        assert result.exit_code == 0, result.output
        summaries[name] = json.loads(path.read_text())
    assert summaries["slow"]["preset"] == "mid" and summaries["slow"]["settings"] == {
        "beta": 100,
        "substeps": 20,
    }
    assert summaries["default"]["settings"] == {}
    assert (
        summaries["slow"]["tip_rms_mm"] != summaries["default"]["tip_rms_mm"]
    )  # the network ran with them
    out = tmp_path / "compare"
    result = invoke(
        "compare",
        "sinusoid",
        "--solvers",
        "rnn-shared",
        "--plant",
        "kinematic",
        "--duration",
        "0.05",
        "--no-mu-gain",
        "--jobs",
        "1",
        "--out",
        str(out),
        "--set",
        "beta=100",
        "--set",
        "substeps=20",
        "--preset",
        "mid",
    )
    assert result.exit_code == 0, result.output
    config = json.loads((out / "config.json").read_text())
    assert config["settings"] == {"beta": 100, "substeps": 20} and config["preset"] == "mid"
    record = json.loads(record_path(out, "rnn-shared").read_text())
    assert record["config"] == config and record["tip_rms_mm"] == summaries["slow"]["tip_rms_mm"]


def test_bad_settings_are_refused_up_front(tmp_path):
    for args, message in (
        (
            ["--solver", "osqp-native", "--set", "options.max_itr=5"],
            "unknown solver option(s) ['max_itr']",
        ),
        (["--solver", "nullspace", "--set", "bogus=1"], "unknown settings ['bogus']"),
        (["--solver", "rnn", "--set", "weights=heavy"], "weights"),
    ):
        result = invoke("run", "sinusoid", *args, "--json", str(tmp_path / "x.json"))
        assert (
            result.exit_code == 2
            and message in result.output
            and len(result.output.splitlines()) == 1
        ), result.output
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ names and kinds
def test_every_qpsolvers_backend_is_named_qpsolvers_name_with_three_aliases():
    registry = qpbench.registry()
    import qpsolvers

    assert {f"qpsolvers:{s}" for s in qpsolvers.available_solvers} <= set(registry.names())
    assert not {"osqp", "proxsuite", "clarabel"} & set(registry.names())
    assert registry.aliases == {
        "osqp": "qpsolvers:osqp",
        "proxsuite": "qpsolvers:proxqp",
        "clarabel": "qpsolvers:clarabel",
    }
    assert qpbench.backend("proxsuite").name == "qpsolvers:proxqp"
    assert parse_solvers("osqp,qpsolvers:osqp,daqp-native") == ["qpsolvers:osqp", "daqp-native"]
    everything = parse_solvers("all")
    assert len(everything) == len(set(everything)) == len(registry.names())


def test_list_groups_the_backends_by_kind():
    result = CliRunner().invoke(cli, ["list"])
    assert result.exit_code == 0
    rows = [
        [cell.strip() for cell in line.split("│")[1:-1]]
        for line in result.output.split("backends")[1].splitlines()
        if line.count("│") == 4
    ]
    kinds: dict[str, tuple[str, str]] = {}
    kind, first = "", ""
    for title, name, also in rows:
        if not name:  # the kind wrapped at the terminal's width: its next line
            kind = f"{kind} {title}"
            kinds[first] = (kind, kinds[first][1])
            continue
        kind = title or kind
        first = name if title else first
        kinds[name] = (kind, also)
    registry = qpbench.registry()
    assert set(kinds) == set(registry.names())
    for name, factory in registry.available.items():
        assert kinds[name][0] == KINDS[factory.kind], name
    assert [KINDS[registry.available[n].kind] for n in kinds] == sorted(
        (KINDS[registry.available[n].kind] for n in kinds), key=list(KINDS.values()).index
    )
    assert kinds["qpsolvers:proxqp"] == (KINDS["qpsolvers"], "proxsuite")


def test_sweep_takes_and_records_the_backend_settings(tmp_path):
    from qpbench.experiments import executors, folders, runner, sweep

    setup = runner.make_setup(
        "sinusoid", None, "kinematic", 0.1, 0, "mid", {"options": {"max_iter": 5}}
    )
    config = sweep.config_of(setup, "sinusoid")
    assert config["preset"] == "mid" and config["settings"] == {"options": {"max_iter": 5}}
    other = runner.make_setup("sinusoid", None, "kinematic", 0.1, 0)
    task = runner.Task("osqp-native", 1)
    run = functools.partial(runner.execute, setup)
    assert executors.dask_key(run, task) != executors.dask_key(
        functools.partial(runner.execute, other), task
    )
    assert executors.dask_key(run, task) == executors.dask_key(
        functools.partial(runner.execute, setup), task
    )
    with folders.ResultFolder(tmp_path, config).open():
        pass
    with pytest.raises(
        ValueError, match="another configuration .preset: "
    ):  # a folder of other settings
        with folders.ResultFolder(tmp_path, sweep.config_of(other, "sinusoid")).open():
            pass
    with pytest.raises(ValueError, match=r"unknown solver option\(s\) \['max_itr'\]"):
        sweep.resolve_backends(["osqp-native"], "default", {"options": {"max_itr": 5}})
    record = runner.execute(setup, runner.Task("osqp-native", 0)).record
    assert "error" not in record and record["backend"] == "osqp-native"


def test_every_backend_merges_native_options_by_one_rule():
    """``presets.merged_options``: tuned < preset < the user's; a non-table named by backend."""
    from qpbench.backends.daqp_flags import QP_TUNED
    from qpbench.backends.hierarchy import DAQP_TUNED
    from qpbench.backends.presets import merged_options, solver_options
    from qpbench.backends.registry import backend

    high = solver_options("daqp", "high")
    key = next(iter(high))  # a tolerance the preset sets
    tuned = {"rho_soft": 1.0, key: 1.0}
    assert merged_options("b", "daqp", "high", None, tuned) == {"rho_soft": 1.0, **high}
    mine = merged_options("b", "daqp", "high", {key: 0.5, "iter_limit": 9}, tuned)
    assert mine == {"rho_soft": 1.0, **high, key: 0.5, "iter_limit": 9}
    with pytest.raises(ValueError, match="backend 'b': setting options must be a table"):
        merged_options("b", "daqp", "default", 3)
    for name in ("daqp-native", "daqp-compiled", "daqp-hqp", "daqp-hqp-compiled", "qpsolvers:daqp"):
        made = backend(name, preset="high", options={"iter_limit": 77})
        tuned = {"daqp-hqp": DAQP_TUNED, "daqp-hqp-compiled": DAQP_TUNED}.get(name, {})
        tuned = QP_TUNED if name == "qpsolvers:daqp" else tuned  # eq_reduction, as daqp-native
        assert made.options == {**tuned, **high, "iter_limit": 77}, name
        with pytest.raises(ValueError, match=f"backend '{name}': setting options must be"):
            backend(name, options=[1])
