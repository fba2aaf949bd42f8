"""Bad input is one line naming it, exit status 2, before any work, nothing written.

Issue 14.1.

The named cases first (a run too long to allocate, a non-finite duration,
an output that cannot be written or lies below a file, click's own usage
errors), then a seeded fuzz test over malformed scenario files and command
lines, in process (click's CliRunner) and a few through the console script.
"""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from qpbench.sim import series
import processes
from qpbench.cli import cli
from qpbench.model.paths import problems_dir

SINUSOID = (problems_dir() / "sinusoid.toml").read_text()
SCRIPT = shutil.which(
    "qpbench", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")
)


def unwritable(tmp_path: Path) -> Path:
    """A folder nobody here can create files in.

    Read-only for a user, a kernel file system for root.
    """
    if os.geteuid() == 0:
        return Path("/sys/qpbench-cannot-write")
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    return folder


def one_line_error(args: list[str], cwd: Path) -> str:
    """Invoke the CLI in ``cwd``; assert exit 2, one line, no traceback, nothing written.

    Return the line.
    """
    before = sorted(cwd.rglob("*"))
    old = os.getcwd()
    os.chdir(cwd)
    try:
        result = CliRunner().invoke(cli, args)
    finally:
        os.chdir(old)
    lines = result.output.splitlines()
    assert result.exit_code == 2, (args, result.output, result.exception)
    assert len(lines) == 1 and lines[0].startswith("qpbench: error: "), (args, result.output)
    assert "Traceback" not in result.output
    assert sorted(cwd.rglob("*")) == before, f"{args} wrote {set(cwd.rglob('*')) - set(before)}"
    return lines[0]


@pytest.fixture
def work(tmp_path):
    """An empty working folder (nothing may appear in it) and a scenario folder beside it."""
    (tmp_path / "work").mkdir()
    (tmp_path / "scenarios").mkdir()
    return tmp_path / "work", tmp_path / "scenarios"


def scenario(folder: Path, text: str, name: str = "bad.toml") -> str:
    path = folder / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return str(path)


# ------------------------------------------------------------------------ the named cases
def test_a_run_too_long_to_hold_is_refused_before_it_starts(work):
    cwd, scenarios = work
    line = one_line_error(["run", "sinusoid", "--solver", "daqp-native", "--duration", "1e9"], cwd)
    assert "duration: 1e+09 s is 1e+12 ticks" in line and "MAX_SERIES_BYTES" in line
    path = scenario(scenarios, SINUSOID.replace("duration = 10.0", "duration = 1e9"))
    for args in (
        ["run", path, "--solver", "daqp-native"],
        ["compare", path, "--out", "x"],
        ["bench", path, "--out", "x"],
        ["sweep", path, "--seeds", "2", "--solvers", "daqp-native", "--out", "x"],
    ):
        assert f"{path}: duration: 1e+09 s" in one_line_error(args, cwd)
    line = one_line_error(
        [
            "sweep",
            "sinusoid",
            "--seeds",
            "2",
            "--solvers",
            "daqp-native",
            "--duration",
            "1e9",
            "--out",
            "x",
        ],
        cwd,
    )
    assert "duration: 1e+09 s is 1e+12 ticks" in line


def test_the_limit_is_the_series_a_run_allocates():
    problem_ticks = series.MAX_SERIES_BYTES // series.Series.bytes_per_tick(7)
    records = series.Series(1000, 7, 1e-3)
    allocated = sum(
        a.nbytes for a in vars(records).values() if hasattr(a, "nbytes") and a.base is None
    )
    assert allocated == 1000 * series.Series.bytes_per_tick(7)
    assert 3_000_000 < problem_ticks < 5_000_000  # about an hour at 1 kHz, as docs/cli.md says


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1", "0", "ten"])
def test_a_duration_that_is_not_a_finite_positive_number_is_one_line(work, value):
    line = one_line_error(
        ["run", "sinusoid", "--solver", "daqp-native", "--duration", value], work[0]
    )
    assert "--duration" in line


def test_each_culprit_of_issue_24_is_named_in_one_line(work):
    """No traceback, exit 2, nothing written, the option or the file and key named (issue 24.5)."""
    cwd, scenarios = work
    run = ["--solver", "nullspace"]
    huge = scenario(scenarios, SINUSOID.replace("duration = 10.0", "duration = 1e308"), "huge.toml")
    physics = scenario(scenarios, SINUSOID + "\n[controller]\nphysics_dt = 0.002\n", "phys.toml")
    tiny = SINUSOID.replace("dt = 0.001", "dt = 1e-7") + "\n[controller]\nphysics_dt = 1e-7\n"
    tiny_dt = scenario(scenarios, tiny, "tiny_dt.toml")
    (cwd / "prev").mkdir()
    (cwd / "prev" / "config.json").write_text('{"problem": "circle"}')
    (cwd / "prev" / ".qpbench.lock").write_text("")  # a folder once used keeps its lock file
    cases = {
        ("run", "sinusoid", *run, "--duration", "1e308"): "duration: 1e+308 s is inf ticks",
        ("run", huge, *run): f"{huge}: duration: 1e+308 s",
        ("compare", huge, "--solvers", "nullspace", "--out", "o"): f"{huge}: duration",
        (
            "stress",
            "--scenarios",
            huge,
            "--solvers",
            "nullspace",
            "--out",
            "o",
        ): f"{huge}: duration",
        ("stress", "--solvers", "nullspace", "--duration", "1e308", "--out", "o"): "inf ticks",
        ("stress", "--solvers", "qpsolvers:osqp", "--set", "options.bogus=1", "--out", "o"): (
            "backend 'qpsolvers:osqp': option(s) ['bogus'] refused by osqp"
        ),
        ("show", str(scenarios)): f"{scenarios}: a folder, not a scenario file",
        ("run", "sinusoid", *run, "--formulation", "soft"): (
            "backend 'nullspace' does not solve formulation 'soft' with the acceleration bounds"
        ),
        ("run", "sinusoid", "--solver", "vprnn", "--formulation", "vfi"): "'vfi'",
        ("video", "sinusoid", *run, "--size", "100000x100000"): "--size 100000x100000: at most",
        ("compare", "sinusoid", "--solvers", "nullspace", "--seed", "-5", "--out", "o"): "'--seed'",
        ("run", "sinusoid", *run, "--seed", "-5"): "'--seed'",
        ("compare", physics, "--solvers", "nullspace", "--out", "o"): (
            f"{physics}: [controller] physics_dt must be in (0, 1 ms]"
        ),
        ("compare", "sinusoid", "--solvers", "nullspace", "--out", "prev"): (
            "another configuration (problem: 'circle' there, 'sinusoid' now)"
        ),
        ("run", tiny_dt, *run): "at most 3702558 ticks = 0.37 s here",
        ("run", "sinusoid", "--solver", "qpsolvers:osqp", "--set", "options.bogus=1"): (
            "backend 'qpsolvers:osqp': option(s) ['bogus'] refused by osqp"
        ),
        ("compare", "sinusoid", "--solvers", "qpsolvers:daqp", "--set", "options.bogus=1"): (
            "backend 'qpsolvers:daqp': option(s) ['bogus'] refused by daqp"
        ),
    }
    for args, words in cases.items():
        line = one_line_error(list(args), cwd)
        assert words in line, (args, line)


def test_a_robot_file_that_is_not_a_urdf_prints_one_line_and_no_parser_output(work):
    cwd, scenarios = work
    (scenarios / "robot.urdf").write_text("not xml")
    path = scenario(
        scenarios, SINUSOID.replace('robot = "lwr4"', f'robot = "{scenarios}/robot.urdf"')
    )
    assert f"{scenarios}/robot.urdf" in Path(path).read_text()
    done = processes.finish(["show", path], cwd, timeout=120)
    assert done.returncode == 2 and done.stdout == "", done.stderr
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("qpbench: error: "), done.stderr
    assert "robot: Pinocchio cannot read" in done.stderr
    assert list(cwd.iterdir()) == []


def test_an_unwritable_out_is_refused_before_the_work(work, tmp_path):
    cwd, _ = work
    folder = unwritable(tmp_path)
    cases = [
        ["compare", "sinusoid", "--solvers", "daqp-native", "--out", str(folder / "out")],
        ["bench", "sinusoid", "--out", str(folder / "out")],
        ["run", "sinusoid", "--solver", "daqp-native", "--json", str(folder / "run.json")],
        [
            "sweep",
            "sinusoid",
            "--seeds",
            "2",
            "--solvers",
            "daqp-native",
            "--out",
            str(folder / "sweep"),
        ],
        ["export-controller", "sinusoid", "--out", str(folder / "controller")],
        ["video", "sinusoid", "--solver", "daqp-native", "--out", str(folder / "clip.mp4")],
    ]
    for args in cases:
        assert "cannot write there" in one_line_error(args, cwd)


def test_an_out_below_a_file_is_one_line(work):
    cwd, _ = work
    blocker = cwd.parent / "a-file"
    blocker.write_text("not a folder")
    for args in (
        ["compare", "sinusoid", "--solvers", "daqp-native", "--out", str(blocker / "out")],
        ["bench", "sinusoid", "--out", str(blocker / "sub" / "out")],
        ["run", "sinusoid", "--solver", "daqp-native", "--json", str(blocker / "run.json")],
    ):
        assert f"{blocker} is a file" in one_line_error(args, cwd)
    assert "is a folder, not a file" in one_line_error(
        ["run", "sinusoid", "--solver", "daqp-native", "--json", str(cwd.parent)], cwd
    )


@pytest.mark.parametrize(
    "args,words",
    [
        (["run", "sinusoid"], "Missing option '--solver'"),
        (["compare", "sinusoid", "--jobs", "0"], "Invalid value for '--jobs'"),
        (["run", "sinusoid", "--solver", "osqp", "--bogus"], "No such option '--bogus'"),
        (["frobnicate"], "No such command 'frobnicate'"),
        (["compare"], "Missing argument 'PROBLEM'"),
        (
            ["run", "sinusoid", "--solver", "osqp", "--preset", "ultra"],
            "Invalid value for '--preset'",
        ),
    ],
)
def test_click_usage_errors_are_one_line(work, args, words):
    line = one_line_error(args, work[0])
    assert words in line and "--help" in line


def test_help_and_version_still_exit_0():
    for args in (["--help"], ["run", "--help"], ["--version"]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 0 and result.output


# ------------------------------------------------------------------------ the fuzz test
NUMBERS = ["-1.0", "0", "0.0", "nan", "inf", "-inf", '"ten"', "true", "[1.0]", "{ a = 1 }", "1e400"]


def malformed_scenarios(rng: random.Random, count: int) -> list[bytes]:
    """``count`` scenario files, each malformed in one seeded way (every one must be refused)."""
    lines = SINUSOID.splitlines()
    keyed = [i for i, line in enumerate(lines) if "=" in line and not line.lstrip().startswith("#")]
    required = [
        "robot",
        "duration",
        "dt",
        "q0",
        "h0",
        "h1",
        "h2",
        "h3",
        "h4",
        "k1",
        "k2",
        "alpha",
        "type",
    ]

    def set_key(key: str, value: str) -> str:
        out = []
        for line in lines:
            name = line.split("=", 1)[0].strip()
            out.append(f"{name} = {value}" if name == key and "=" in line else line)
        return "\n".join(out) + "\n"

    makers = [
        lambda: set_key(
            rng.choice(["duration", "dt"]), rng.choice([*NUMBERS, "1e9", "1e30", "1e308"])
        ),
        lambda: SINUSOID + f"\n[controller]\nphysics_dt = {rng.choice(['0.002', '3e-4', '1.0'])}\n",
        lambda: set_key(rng.choice(["h1", "h2", "h4", "k1", "k2", "alpha"]), rng.choice(NUMBERS)),
        lambda: set_key(rng.choice(["h0", "h3"]), rng.choice(["-1.0", "nan", '"x"', "-inf"])),
        lambda: set_key(
            "q0",
            rng.choice(
                [
                    "[0.3, -0.25]",
                    "[0.3, -0.25, -0.3, 1.45, 0.2, -1.3, nan]",
                    "3",
                    '["a", 1, 2, 3, 4, 5, 6]',
                    "[9.0, 0, 0, 0, 0, 0, 0]",
                    "[]",
                ]
            ),
        ),
        lambda: set_key(
            rng.choice(["robot", "formulation"]), rng.choice(['"no-such-robot"', "3", '"x"'])
        ),
        lambda: set_key("insertion", rng.choice(["-0.1", "0", "5.0", "nan", '"deep"'])),
        lambda: set_key("type", rng.choice(['"spiral"', "1", '""'])),
        lambda: set_key("amplitude", rng.choice(["[0.03]", "[0.03, 0.02, nan]", '"big"'])),
        lambda: set_key("frequency", rng.choice(["-0.1", "nan", '"fast"'])),
        lambda: set_key("dt", "0.5"),  # alpha * dt > 1
        lambda: (
            (key := rng.choice(required))
            and "\n".join(line for line in lines if line.split("=", 1)[0].strip() != key)
        ),
        lambda: (
            SINUSOID
            + rng.choice(["\nbogus = 1\n", "\n[weights]\nh0 = 0.1\n", "\n[nonsense]\nx = 1\n"])
        ),
        lambda: SINUSOID.replace(
            "[weights]", f"[weights]\n{rng.choice(['h5', 'beta', 'gain'])} = 1.0"
        ),
        lambda: SINUSOID.replace("[trocar]\n", "[trocar]\npoint = [0.0, 0.0, 2.0]\n"),
        lambda: SINUSOID[: rng.randrange(0, SINUSOID.index("[weights]"))],
        lambda: (
            "\n".join(lines[:k] + [lines[k][: lines[k].index("=") + 1]] + lines[k + 1 :])
            if (k := rng.choice(keyed))
            else ""
        ),
        lambda: SINUSOID.replace("weights]", "weights"),
        lambda: "weights = 3\n" + SINUSOID.split("[weights]")[0],
        lambda: bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))),
        lambda: SINUSOID.encode()[:40] + b"\xff\xfe" + SINUSOID.encode()[40:],
    ]
    files = []
    for _ in range(count):
        made = rng.choice(makers)()
        files.append(made if isinstance(made, bytes) else made.encode())
    return files


def malformed_command_lines(
    rng: random.Random, count: int, path: str, blocker: Path
) -> list[list[str]]:
    """``count`` command lines, each wrong in one seeded way (every one must be refused)."""
    bad = [
        ["--duration", rng.choice(["nan", "inf", "-2", "0", "x", "1e9", "1e300", "1e308"])],
        ["--seed", rng.choice(["x", "1.5", "", "-5"])],
        ["--plant", rng.choice(["wooden", "", "DYNAMIC"])],
        ["--formulation", rng.choice(["papers", "x"])],
        ["--preset", rng.choice(["ultra", "HIGH"])],
        ["--set", rng.choice(["nonsense", "=3", "x.=1", "1a=2", ".x=1"])],
        [
            "--set",
            rng.choice(
                ["bogus_setting=1", "options.max_itr=5", "options.max_iter=fast", "options=5"]
            ),
        ],
        ["--bogus-flag"],
        ["extra-argument"],
    ]
    commands = {
        "run": ["run", path, "--solver", "osqp-native"],
        "compare": ["compare", path, "--solvers", "osqp-native,nullspace", "--out", "out"],
        "perf": ["perf", path, "--solvers", "osqp-native", "--ticks", "10"],
    }
    lines = []
    for _ in range(count):
        kind = rng.randrange(5)
        command = rng.choice(list(commands))
        if kind == 0:
            lines.append([*commands[command], *rng.choice(bad)])
        elif kind == 1:
            solvers = rng.choice(["magic", "osqp,magic", ",", "qpsolvers:nothing", "rnn-sharde"])
            lines.append(
                ["run", path, "--solver", solvers]
                if command == "run"
                else ["compare", path, "--solvers", solvers, "--out", "out"]
            )
        elif kind == 2:
            lines.append(
                [
                    "compare",
                    path,
                    "--solvers",
                    "nullspace",
                    "--out",
                    str(blocker / rng.choice(["o", "a/b"])),
                ]
            )
        elif kind == 3:
            lines.append(
                [
                    "run",
                    rng.choice(["no-such-problem", "/no/such/file.toml", "sinusoid.tom"]),
                    "--solver",
                    "nullspace",
                ]
            )
        else:
            lines.append(
                rng.choice(
                    [
                        ["compare", path, "--jobs", "-1"],
                        ["compare", path, "--series-every", "0"],
                        ["bench", path, "--instances", "1"],
                        ["bench", path, "--settings", "ultra"],
                        ["perf", path, "--ticks", "3"],
                        ["report", str(blocker)],
                        ["report", str(Path(path).parent)],
                        ["show", str(Path(path).parent)],
                        ["run", path, "--solver", "qpsolvers:osqp", "--set", "options.bogus=1"],
                        ["video", path, "--solver", "nullspace", "--size", "100000x100000"],
                        [rng.choice(["rn", "comapre"])],
                    ]
                )
            )
    return lines


def test_fuzzed_bad_input_is_always_one_line_exit_2_and_writes_nothing(work):
    cwd, scenarios = work
    rng = random.Random(20261214)
    blocker = cwd.parent / "a-file"
    blocker.write_text("x")
    files = malformed_scenarios(rng, 160)
    for i, text in enumerate(files):
        path = scenario(scenarios, text, f"fuzz{i:03d}.toml")
        args = rng.choice(
            [
                ["run", path, "--solver", "nullspace", "--json", "run.json"],
                ["compare", path, "--solvers", "nullspace", "--out", "out"],
                ["bench", path, "--solvers", "qpsolvers:daqp", "--out", "bench"],
            ]
        )
        one_line_error(args, cwd)
    valid = scenario(scenarios, SINUSOID, "valid.toml")
    commands = malformed_command_lines(rng, 100, valid, blocker)
    for args in commands:
        one_line_error(args, cwd)
    assert len(files) + len(commands) >= 200


@pytest.mark.skipif(SCRIPT is None, reason="console script not installed")
def test_bad_input_through_the_console_script(work):
    cwd, scenarios = work
    bad = scenario(scenarios, SINUSOID.replace("dt = 0.001", "dt = -1"))
    cases = [
        ["run", bad, "--solver", "nullspace"],
        ["run", "sinusoid", "--solver", "nullspace", "--duration", "nan"],
        ["compare", "sinusoid", "--duration", "1e9", "--out", "o"],
        ["run", "sinusoid"],
        ["compare", "--nope"],
    ]
    for args in cases:
        done = subprocess.run([SCRIPT, *args], cwd=cwd, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, (args, done.stderr)
        assert done.stdout == "" and len(done.stderr.strip().splitlines()) == 1, (args, done.stderr)
        assert done.stderr.startswith("qpbench: error: ")
    assert list(cwd.iterdir()) == []
