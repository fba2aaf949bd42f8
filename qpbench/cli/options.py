"""What every command shares: one-line errors, the options, the exit statuses (``docs/cli.md``).

Light on purpose, like :mod:`qpbench.cli` and :mod:`qpbench.cli.experiment_commands`:
the options' choices come from the catalogs (``qpbench.*.catalog``), so that
``qpbench --help`` imports no solver, CasADi, MuJoCo or Matplotlib (issue 24).
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import click

from qpbench.backends.catalog import PRESETS
from qpbench.model.catalog import FORMULATIONS
from qpbench.model.schema import ScenarioError
from qpbench.sim.catalog import PLANT_NAMES


#: Exit status of an interrupted command (128 + SIGINT, as a shell reports it).
INTERRUPTED = 130


class InputError(click.ClickException):
    """A user error: one line on stderr, exit status 2."""

    exit_code = 2

    def show(self, file: Any = None) -> None:
        click.echo(f"qpbench: error: {self.message}", err=True)


class OneLineGroup(click.Group):
    """A group whose usage errors (click's own) are one line, like every other error, and exit 2."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        try:
            value = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.UsageError as exc:
            hint = f" (see {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
            error = InputError(f"{exc.format_message()}{hint}".replace("\n", " "))
            if not standalone_mode:
                raise error from None
            error.show()
            sys.exit(error.exit_code)
        except click.ClickException as exc:
            if not standalone_mode:
                raise
            exc.show()
            sys.exit(exc.exit_code)
        except (click.Abort, KeyboardInterrupt):
            if not standalone_mode:
                raise
            click.echo("qpbench: interrupted", err=True)
            sys.exit(INTERRUPTED)
        if standalone_mode:
            sys.exit(value if isinstance(value, int) else 0)
        return value


def user_errors(command: Callable) -> Callable:
    """Turn the library's input errors into :class:`InputError` (no traceback)."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except (ScenarioError, ValueError, FileNotFoundError, json.JSONDecodeError) as exc:
            raise InputError(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None

    return wrapper


class Duration(click.ParamType):
    """Seconds: a finite positive number (the run's size is checked against the problem later)."""

    name = "seconds"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> float:
        try:
            seconds = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number of seconds", param, ctx)
        if not (math.isfinite(seconds) and seconds > 0):
            self.fail(f"{value!r} is not a finite positive number of seconds", param, ctx)
        return seconds


formulation_option = click.option(
    "--formulation",
    type=click.Choice(FORMULATIONS),
    default=None,
    help="Override the scenario's formulation.",
)


plant_option = click.option(
    "--plant",
    type=click.Choice(PLANT_NAMES),
    default="dynamic",
    show_default=True,
    help="MuJoCo dynamics (Table I joint gains), q integrated exactly from qdot, or MuJoCo with "
    "stiff joints.",
)


duration_option = click.option(
    "--duration",
    type=Duration(),
    default=None,
    help="Seconds to simulate (default: the scenario's).",
)


rerun_option = click.option("--rerun", is_flag=True, help="Redo runs already finished in --out.")


def jobs_option(help: str) -> Callable:
    """``--jobs N``: parallel worker processes, the CPU count by default."""
    return click.option(
        "--jobs",
        type=click.IntRange(min=1),
        default=os.cpu_count() or 1,
        show_default="CPU count",
        help=help,
    )


def series_every_option(default: int, help: str) -> Callable:
    """``--series-every N``: store every N-th tick of the time series."""
    return click.option(
        "--series-every", type=click.IntRange(min=1), default=default, show_default=True, help=help
    )


budget_option = click.option(
    "--budget-us",
    type=float,
    default=None,
    help="Deadline of a control tick in µs for the deadline-miss counts "
    "(default: the control period, 1000 µs at 1 kHz).",
)


seed_option = click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of random initial states.",
)


def backend_options(command: Callable) -> Callable:
    """``--preset`` and ``--set KEY=VALUE`` (repeatable).

    Every backend's accuracy preset and settings.
    """
    command = click.option(
        "--set",
        "assignments",
        multiple=True,
        metavar="KEY=VALUE",
        help="A backend setting (repeatable; VALUE as TOML: 5, 1e-6, true, text), "
        "options.NAME=VALUE for a native solver option.",
    )(command)
    return click.option(
        "--preset",
        type=click.Choice(list(PRESETS)),
        default="default",
        show_default=True,
        help="Accuracy preset of every backend.",
    )(command)


def scheduler_option(command: Callable) -> Callable:
    """``--scheduler ADDRESS``: run the tasks on a running Dask scheduler.

    Instead of local processes.
    """
    return click.option(
        "--scheduler",
        default=None,
        help="Address of a running Dask scheduler (tcp://host:8786) to run the runs on.",
    )(command)


def parse_solvers(spec: str) -> list[str]:
    """``all`` or a comma-separated list of backend names or aliases.

    Returns backend names, each once, each checked.
    """
    from qpbench.backends.registry import registry as backend_registry

    registry = backend_registry()
    if spec == "all":
        return registry.names()
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise ValueError("--solvers is empty")
    return list(dict.fromkeys(registry.resolve(name) for name in names))


def names_of(spec: str, option: str) -> list[str]:
    """The comma-separated names of ``option``, each once; an error for none."""
    names = list(dict.fromkeys(s.strip() for s in spec.split(",") if s.strip()))
    if not names:
        raise ValueError(f"{option} is empty")
    return names
