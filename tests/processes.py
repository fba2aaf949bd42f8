"""The ``qpbench`` console script as the tests start it: a process group of its own, SIGINT reset.

A test suite started as a background job of a non-interactive shell inherits
SIGINT ignored, and so would every process it starts; :func:`start` and
:func:`finish` reset it in the child (``restore_signals``), so that a test
that sends SIGINT exercises the command, not the shell that launched pytest.
The command runs in ``cwd`` (never the repository root, whose source
``qpbench/`` would shadow the installed package and its ``qpbench.solvers``).
"""

from __future__ import annotations

import fcntl
import os
import pty
import re
import shutil
import signal
import struct
import subprocess
import sys
import termios
import threading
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


def finish(
    args: list[str], cwd: Path, timeout: float = 300, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """``qpbench ARGS`` in ``cwd`` to its end; ``env``: variables added to this environment."""
    return subprocess.run(
        command(args),
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=_default_sigint,
        env=None if env is None else {**os.environ, **env},
    )


#: What a terminal's output holds besides the text: colours, cursor moves, titles.
ESCAPES = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07")


def in_terminal(
    args: list[str], cwd: Path, columns: int = 80, piped: bool = False, timeout: float = 300
) -> subprocess.CompletedProcess:
    """``qpbench ARGS`` in a pseudo-terminal ``columns`` wide (no ``COLUMNS`` in its environment).

    Its stdin and stdout are the terminal (``piped``: stdout is a pipe, as in ``qpbench list |
    less``); stderr is a pipe.  The returned stdout is the terminal's text, escapes removed.
    """
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    process = subprocess.Popen(
        command(args),
        cwd=cwd,
        stdin=slave,
        stdout=subprocess.PIPE if piped else slave,
        stderr=subprocess.PIPE,
        env={**env, "TERM": "xterm-256color"},
        preexec_fn=_default_sigint,
    )
    os.close(slave)
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the terminal's last writer is gone
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    out, err = process.communicate(timeout=timeout)
    reader.join(timeout=10)
    os.close(master)
    text = out.decode() if piped else b"".join(chunks).decode(errors="replace")
    return subprocess.CompletedProcess(
        process.args, process.returncode, ESCAPES.sub("", text).replace("\r", ""), err.decode()
    )
