"""Progress of the long commands, one implementation for all of them.

In a terminal, rich's live bar (:func:`rich_bar`); elsewhere (a pipe, a file, a
CI log) a plain line on stderr at a steady interval and once at the end
(:class:`PlainProgress`): what is done of the total, the time elapsed and an
estimate of the rest.  The interval is :data:`INTERVAL_S`, or the
environment's ``QPBENCH_PROGRESS_INTERVAL`` (seconds, ``docs/cli.md``).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

#: Seconds between two plain progress lines.
INTERVAL_S = 10.0
#: The environment variable that sets another interval (seconds, > 0).
INTERVAL_VARIABLE = "QPBENCH_PROGRESS_INTERVAL"


def interval_s(environ: dict[str, str] | None = None) -> float:
    """The plain lines' interval: ``QPBENCH_PROGRESS_INTERVAL`` if a positive number, else 10 s."""
    text = (os.environ if environ is None else environ).get(INTERVAL_VARIABLE, "")
    try:
        value = float(text)
    except ValueError:
        return INTERVAL_S
    return value if math.isfinite(value) and value > 0 else INTERVAL_S


def clock_text(seconds: float) -> str:
    """``M:SS`` or ``H:MM:SS``."""
    whole = int(round(seconds))
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


@dataclass
class _Task:
    description: str
    total: float
    unit: str
    completed: float = 0.0


class PlainProgress:
    """The subset of rich's :class:`~rich.progress.Progress` the commands use, as plain lines.

    A line (:meth:`line`) every ``interval`` seconds of ``clock`` while started (a background
    thread, ``background``; :meth:`update` checks too), one when every task is done, or else
    one at :meth:`stop`.  Tasks with a
    ``unit`` count ``done/total unit``; the others read as a percentage.
    """

    def __init__(
        self,
        stream: TextIO | None = None,
        interval: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        background: bool = True,
    ) -> None:
        self.stream = stream
        self.interval = interval_s() if interval is None else interval
        self.clock = clock
        self.background = background
        self.tasks: dict[TaskID, _Task] = {}
        self.latest = ""
        self.started: float | None = None
        self.printed = 0.0
        self.finished = False
        self.lock = threading.RLock()
        self.done = threading.Event()
        self.thread: threading.Thread | None = None

    def add_task(self, description: str, total: float = 100.0, unit: str = "", **_: Any) -> TaskID:
        """A new task of ``total`` (in ``unit``)."""
        with self.lock:
            task = TaskID(len(self.tasks))
            self.tasks[task] = _Task(description, float(total), unit)
            self.latest = description or self.latest
        return task

    def update(
        self,
        task: TaskID,
        completed: float | None = None,
        advance: float | None = None,
        description: str | None = None,
        **_: Any,
    ) -> None:
        """Set or advance ``task``, then print a line if one is due."""
        with self.lock:
            state = self.tasks[task]
            if completed is not None:
                state.completed = float(completed)
            if advance is not None:
                state.completed += advance
            if description:
                state.description = self.latest = description
        self.tick()

    @property
    def is_started(self) -> bool:
        """Whether :meth:`start` was called and :meth:`stop` not yet."""
        return self.started is not None

    def start(self) -> None:
        """Start the clock (and the thread); again: nothing."""
        with self.lock:
            if self.started is not None:
                return
            self.started = self.printed = self.clock()
            self.finished = False
            self.done.clear()
        if self.background:
            self.thread = threading.Thread(target=self._ticker, daemon=True)
            self.thread.start()

    def stop(self) -> None:
        """The last line, if started; the thread ends."""
        if self.started is None:
            return
        self.done.set()
        if self.thread is not None:
            self.thread.join(timeout=1.0)
            self.thread = None
        with self.lock:
            if not self.finished:
                self._print()
            self.started = None

    def complete(self) -> bool:
        """Whether every task is done (none: not)."""
        with self.lock:
            return bool(self.tasks) and all(t.completed >= t.total for t in self.tasks.values())

    def tick(self) -> None:
        """Print a line if started and ``interval`` has passed since the last one; the line that
        says done at once, and then no other until :meth:`stop`."""
        with self.lock:
            if self.started is None or self.finished:
                return
            if self.complete() or self.clock() - self.printed >= self.interval:
                self._print()
                self.finished = self.complete()

    def line(self) -> str:
        """``progress: DONE/TOTAL UNIT, M:SS elapsed, about M:SS left (LATEST)``."""
        with self.lock:
            tasks = list(self.tasks.values())
            elapsed = self.clock() - (self.started if self.started is not None else self.clock())
            done = sum(min(t.completed, t.total) for t in tasks)
            total = sum(t.total for t in tasks)
            units = {t.unit for t in tasks}
            unit = units.pop() if len(units) == 1 else ""
            amount = (
                f"{math.floor(done)}/{total:.0f} {unit}"
                if unit
                else f"{100.0 * done / total if total else 0.0:.0f} %"
            )
            if total and done >= total:
                rest = "done"
            elif done > 0:
                rest = f"about {clock_text(elapsed * (total - done) / done)} left"
            else:
                rest = "rest unknown"
            latest = f" ({self.latest})" if self.latest else ""
            return f"progress: {amount}, {clock_text(elapsed)} elapsed, {rest}{latest}"

    def _print(self) -> None:
        stream = self.stream or sys.stderr
        stream.write(self.line() + "\n")
        stream.flush()
        self.printed = self.clock()

    def _ticker(self) -> None:
        while not self.done.wait(self.interval):
            self.tick()

    def __enter__(self) -> PlainProgress:
        self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()


#: A progress display: rich's bar in a terminal, :class:`PlainProgress` elsewhere.
Bar = Progress | PlainProgress


def rich_bar(console: Console) -> Progress:
    """The live bar on ``console``."""
    return Progress(
        TextColumn("{task.description:<28}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


def bar_for(console: Console) -> Bar:
    """:func:`rich_bar` where ``console`` is a terminal, else :class:`PlainProgress`."""
    return rich_bar(console) if console.is_terminal else PlainProgress()


def stop(bar: Bar) -> None:
    """Stop ``bar`` if it was started (stopping one that never started prints an empty line)."""
    if isinstance(bar, PlainProgress):
        bar.stop()
    elif bar.live.is_started:
        bar.stop()


def comparison_progress(bar: Bar, parallel: bool) -> Callable[[str, float, int, int], None]:
    """A :data:`qpbench.experiments.compare.ProgressCallback` drawing on ``bar``.

    A row per run on a terminal; one row of runs for a pool, or for plain lines (the runs done,
    the current one's fraction added).
    """
    rows: dict[str, TaskID] = {}
    reached = [0.0]

    def update(label: str, fraction: float, done: int, total: int) -> None:
        bar.start()
        if parallel or isinstance(bar, PlainProgress):
            if "pool" not in rows:
                what = f"{total} runs in parallel" if parallel else f"{total} runs"
                rows["pool"] = bar.add_task(what, total=total, unit="runs")
            reached[0] = max(reached[0], done + (fraction if fraction < 1.0 else 0.0))
            what = f"{label} done" if fraction >= 1.0 else label
            bar.update(rows["pool"], completed=reached[0], description=what)
            return
        if label not in rows:
            rows[label] = bar.add_task(label, total=1.0)
        bar.update(rows[label], completed=fraction)

    return update
