"""The ``qpbench`` console script as the tests start it: a process group of its own, SIGINT reset.

A test suite started as a background job of a non-interactive shell inherits
SIGINT ignored, and so would every process it starts; :func:`start` and
:func:`finish` reset it in the child (``restore_signals``), so that a test
that sends SIGINT exercises the command, not the shell that launched pytest.
The command runs in ``cwd`` (never the repository root, whose source
``qpbench/`` would shadow the installed package and its ``qpbench.solvers``).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

#: The installed console script (beside this interpreter first).
SCRIPT = shutil.which(
    "qpbench", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")
)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def command(args: list[str]) -> list[str]:
    """The console script with ``args``; an error if the package is not installed with it."""
    assert SCRIPT is not None, "the qpbench console script is not installed (pip install .)"
    return [SCRIPT, *args]


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    """``qpbench ARGS`` in ``cwd``, in a new session (a signal to its group reaches its workers)."""
    return subprocess.Popen(
        command(args),
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_default_sigint,
    )


def finish(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """``qpbench ARGS`` in ``cwd`` to its end."""
    return subprocess.run(
        command(args),
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=_default_sigint,
    )
