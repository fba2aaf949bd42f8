"""Silence what a C or C++ library writes to the process's stderr (file descriptor 2).

A library such as urdfdom (under Pinocchio) prints its parse errors there
before raising; qpbench reports the error in one line instead (issue 24).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def native_stderr_silenced() -> Iterator[None]:
    """Within the block, file descriptor 2 goes to ``os.devnull``; restored on exit."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
