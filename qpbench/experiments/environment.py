"""The machine an experiment ran on: ``environment.json`` of every result folder.

Python, the platform, the CPU model and the versions of the packages that
decide the numbers (:data:`PACKAGES`), written when the experiment starts,
so that a figure is never read without the machine that produced it.
"""

from __future__ import annotations

import os
import platform
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from qpbench.common.files import write_json

#: Packages whose versions the environment lists (distribution names).
PACKAGES = (
    "qpbench",
    "numpy",
    "scipy",
    "casadi",
    "pin",
    "mujoco",
    "qpsolvers",
    "osqp",
    "proxsuite",
    "clarabel",
    "daqp",
    "piqp",
    "quadprog",
    "matplotlib",
    "imageio-ffmpeg",
)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def environment() -> dict[str, Any]:
    """Python, platform, CPU and the versions of :data:`PACKAGES`, now.

    None where not installed.
    """
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "packages": versions,
        "recorded": time.strftime("%Y-%m-%d %H:%M:%S %z"),
    }


def record_environment(folder: Path) -> None:
    """Write :func:`environment` to ``folder/environment.json``.

    The runs' machine, for the report.
    """
    write_json(Path(folder) / "environment.json", environment())
