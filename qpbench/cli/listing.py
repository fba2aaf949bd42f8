"""``qpbench list``: the shipped scenarios and the backends, without building or importing them.

The descriptions come from the scenario files (:mod:`qpbench.model.catalog`),
the backends from their modules' declarations and a look-up of the libraries
they need (:mod:`qpbench.backends.catalog`), so that the command answers in a
fraction of a second (issue 24); ``qpbench show`` and ``qpbench run`` load
and check for real.
"""

from __future__ import annotations

from rich.table import Table

from qpbench.backends.catalog import KINDS, listing
from qpbench.model.catalog import description, list_problems
from qpbench.report.terminal import out_console


def list_problems_and_backends() -> None:
    """Print the problems, the backends by kind with their aliases, and the unavailable ones."""
    table = Table(title="problems")
    table.add_column("name", no_wrap=True)  # a name is never cut; a description wraps
    table.add_column("description", overflow="fold")
    for name in list_problems():
        try:
            table.add_row(name, description(name))
        except ValueError as exc:
            table.add_row(name, f"[red]invalid: {exc}[/red]")
    out_console.print(table)
    found = listing()
    aliases: dict[str, list[str]] = {}
    for alias, target in found.aliases.items():
        aliases.setdefault(target, []).append(alias)
    groups: dict[str, list[str]] = {kind: [] for kind in KINDS}
    for name, kind in found.kinds.items():
        groups.setdefault(kind, []).append(name)
    table = Table(title="backends")
    for column in ("kind", "name", "also"):
        table.add_column(column, no_wrap=column == "name")
    for kind, names in groups.items():
        for i, name in enumerate(names):
            table.add_row(
                KINDS.get(kind, kind) if i == 0 else "",
                name,
                ", ".join(aliases.get(name, [])),
                end_section=i == len(names) - 1,
            )
    out_console.print(table)
    if found.unavailable:
        table = Table(title="backends unavailable here")
        for column in ("name", "reason"):
            table.add_column(column, no_wrap=column == "name", overflow="fold")
        for name, reason in found.unavailable.items():
            table.add_row(name, f"[red]{reason}[/red]")
        out_console.print(table)
