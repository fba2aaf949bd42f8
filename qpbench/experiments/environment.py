"""The machine an experiment ran on: ``environment.json`` of every result folder.

Python, the platform, the CPU (model name, family and model numbers, clock,
whether it is virtualized, its frequency governor and boost state where
``/sys/devices/system/cpu`` says), the load average and the versions of the
packages that decide the numbers (:data:`PACKAGES`), written when the
experiment starts, so that a figure is never read without the machine that
produced it; and, once the results are summarized, a checksum of their
non-timing values (:func:`record_checksum`: two machines that agree on it
computed the same motions and verdicts).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from qpbench.common.files import json_ready, write_json
from qpbench.experiments.runner import TIMING_KEYS

#: Where Linux describes the CPUs' frequency scaling.
CPU_SYSFS = Path("/sys/devices/system/cpu")
#: Record keys that depend on the machine and are left out of the checksum: the timings, where a
#: run ran, and the bench's runtimes (every key that starts with ``runtime``).
MACHINE_KEYS = (*TIMING_KEYS, "worker")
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


def cpuinfo_fields(text: str | None = None) -> dict[str, str]:
    """The first CPU's ``key: value`` lines of ``/proc/cpuinfo`` (``text``), keys in lower case."""
    if text is None:
        try:
            text = Path("/proc/cpuinfo").read_text()
        except OSError:
            return {}
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block only
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip().lower(), value.strip())
    return fields


def cpu_details(fields: Mapping[str, str]) -> dict[str, Any]:
    """``cpu_id``, ``cpu_mhz`` and ``virtualized`` from ``/proc/cpuinfo``'s ``fields``.

    ``cpu_id``: the family, model and stepping numbers (what a masked model name such as
    ``AMD EPYC`` hides); ``cpu_mhz``: the first CPU's clock now; ``virtualized``: the
    ``hypervisor`` flag.  None where ``/proc/cpuinfo`` does not say.
    """
    numbers = [
        f"{key} {fields[key]}" for key in ("cpu family", "model", "stepping") if key in fields
    ]
    mhz = fields.get("cpu mhz")
    flags = fields.get("flags")
    return {
        "cpu_id": ", ".join(numbers) or None,
        "cpu_mhz": float(mhz) if mhz else None,
        "virtualized": None if flags is None else "hypervisor" in flags.split(),
    }


def read_first(paths: Iterable[Path]) -> str | None:
    """The stripped text of the first readable file of ``paths``, None if none is."""
    for path in paths:
        try:
            return path.read_text().strip()
        except OSError:
            continue
    return None


def frequency_governor(root: Path = CPU_SYSFS) -> str | None:
    """The first CPU's cpufreq governor (``performance``, ``powersave``, ...), or None."""
    return read_first([root / "cpu0" / "cpufreq" / "scaling_governor"])


def boost_state(root: Path = CPU_SYSFS) -> str | None:
    """``on`` or ``off``: the CPUs' turbo boost, where the kernel says; None if it does not.

    acpi-cpufreq's or amd-pstate's ``boost``, intel_pstate's ``no_turbo`` (inverted).
    """
    boost = read_first([root / "cpufreq" / "boost", root / "cpu0" / "cpufreq" / "boost"])
    if boost in ("0", "1"):
        return "on" if boost == "1" else "off"
    no_turbo = read_first([root / "intel_pstate" / "no_turbo"])
    if no_turbo in ("0", "1"):
        return "off" if no_turbo == "1" else "on"
    return None


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages now (``os.getloadavg``), None where unknown."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def environment() -> dict[str, Any]:
    """Python, platform, CPU, its scaling and load, and the versions of :data:`PACKAGES`, now.

    None where not installed or not readable.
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
        **cpu_details(cpuinfo_fields()),
        "cpu_count": os.cpu_count(),
        "frequency_governor": frequency_governor(),
        "boost": boost_state(),
        "load_average": load_average(),
        "packages": versions,
        "recorded": time.strftime("%Y-%m-%d %H:%M:%S %z"),
    }


def record_environment(folder: Path) -> None:
    """Write :func:`environment` to ``folder/environment.json``.

    The runs' machine, for the report.
    """
    write_json(Path(folder) / "environment.json", environment())


def results_checksum(rows: Iterable[Mapping[str, Any]]) -> str:
    """SHA-256 of ``rows`` without their machine-dependent keys, as canonical JSON.

    Left out: :data:`MACHINE_KEYS` and the bench's ``runtime*``; canonical: sorted keys,
    floats as Python writes them.
    """
    kept = [
        {k: v for k, v in row.items() if k not in MACHINE_KEYS and not k.startswith("runtime")}
        for row in rows
    ]
    text = json.dumps(json_ready(kept), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def record_checksum(folder: Path, rows: list[dict[str, Any]], of: str) -> None:
    """Add :func:`results_checksum` of ``rows`` to ``folder``'s ``environment.json``.

    ``of`` names what ``rows`` are (the file that holds them).  Written atomically; a folder
    without an environment record (one written before it) is left without one: the
    machine of now is not the machine that ran.
    """
    path = Path(folder) / "environment.json"
    try:
        env = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    env["results_sha256"] = results_checksum(rows)
    env["results_checksum_of"] = f"{of}, {len(rows)} rows, timing keys left out"
    write_json(path, env)
