"""The C sources of the compiled ticks and the DAQP each links: the two flavours of ``qpbench/c``.

:data:`QP_TICK` is one QP of any formulation solved by casadi's DAQP (0.5,
headers and ``libdaqp.so`` in the casadi wheel; ``daqp-compiled``);
:data:`HIERARCHY_TICK` is the strict hierarchy of the ``hierarchy``
formulation solved by the DAQP of the ``daqp`` package (0.11, its Python
extension module, whose C API ``qpbench/c/daqp_hqp_api.h`` declares;
``daqp-hqp-compiled``).  Both compile with the shared ``qpbench_common.h``
and ``qpbench_tick_api.h`` behind the API of ``qpbench_controller.h``.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Callable

import casadi as ca


#: The hand-written files every tick compiles with its template, and those that go with an export
#: (package data of ``qpbench/c``).
COMMON = ("qpbench_controller.h", "qpbench_common.h", "qpbench_tick_api.h")


EXPORT_EXTRAS = ("driver.c", "Makefile")


#: DAQP settings of the ``daqp`` package (``daqp.Model().settings``) where casadi's DAQP defaults
#: differ.
DAQP_SETTINGS = {"pivot_tol": 1e-8, "iter_limit": 10000}


#: Settings the C controller takes by name (``qpbench_controller_set``), besides ``accuracy``.
SETTABLE = (
    "primal_tol",
    "dual_tol",
    "zero_tol",
    "pivot_tol",
    "progress_tol",
    "cycle_tol",
    "iter_limit",
    "fval_bound",
    "eta_prox",
    "rho_soft",
    "rel_subopt",
    "abs_subopt",
)


#: Those of the hierarchy's tick (DAQP 0.11's settings, ``qpbench_hierarchy.c``).
HIERARCHY_SETTABLE = (
    "primal_tol",
    "dual_tol",
    "zero_tol",
    "pivot_tol",
    "progress_tol",
    "cycle_tol",
    "iter_limit",
    "fval_bound",
    "eps_prox",
    "eta_prox",
    "rho_soft",
    "w_soft",
    "sing_tol",
    "refactor_tol",
)


#: The DAQP release whose API ``qpbench/c/daqp_hqp_api.h`` declares (the hierarchy's tick links it).
DAQP_HQP_VERSION = "0.11."


@dataclass(frozen=True)
class DaqpLocation:
    """A DAQP to link: compiler flags (the rpath included), what identifies it in the cache key."""

    flags: tuple[str, ...]
    identity: str
    include: Path | None = None
    lib: Path | None = None


def daqp_location() -> DaqpLocation:
    """casadi's DAQP: ``casadi/include/daqp`` and ``casadi/libdaqp.so``.

    FileNotFoundError if missing.
    """
    root = Path(ca.__file__).resolve().parent
    include = root / "include" / "daqp"
    if not (include / "api.h").exists() or not (root / "libdaqp.so").exists():
        raise FileNotFoundError(
            f"no DAQP in the casadi package at {root} (libdaqp.so and include/daqp/api.h)"
        )
    headers = "".join((include / name).read_text() for name in ("types.h", "api.h", "utils.h"))
    flags = (f"-I{include}", f"-L{root}", "-ldaqp", f"-Wl,-rpath,{root}", "-lm")
    return DaqpLocation(flags, headers, include, root)


def daqp_module_location() -> DaqpLocation:
    """The ``daqp`` package's DAQP, its Python extension module, which exports DAQP's C API.

    ValueError if its release is not :data:`DAQP_HQP_VERSION` (the one whose
    API ``daqp_hqp_api.h`` declares).  The module's own references to Python
    resolve in the Python process that loads the tick; an exported
    controller links libpython for them, or DAQP's sources (``docs/deploy.md``).
    """
    import daqp

    version = importlib.metadata.version("daqp")
    if not version.startswith(DAQP_HQP_VERSION):
        raise ValueError(
            f"daqp {version} is installed; the hierarchy's tick declares DAQP "
            f"{DAQP_HQP_VERSION}x's C API"
        )
    module = Path(daqp.__file__).resolve()
    flags = (str(module), f"-Wl,-rpath,{module.parent}", "-lm")
    return DaqpLocation(flags, f"daqp {version} {module}", None, module.parent)


@dataclass(frozen=True)
class Flavour:
    """A kind of compiled tick: its template in ``qpbench/c``, the DAQP it links, its settings."""

    name: str
    template: tuple[str, ...]
    settable: tuple[str, ...]
    locate: Callable[[], DaqpLocation]

    def sources(self) -> dict[str, str]:
        """The hand-written files of the tick."""
        return template_sources(self.template + COMMON)


#: One QP of any formulation by casadi's DAQP (``daqp-compiled``); the strict hierarchy by the
#: ``daqp`` package's hierarchical QP, on the ``hierarchy`` formulation (``daqp-hqp-compiled``).
QP_TICK = Flavour("qp", ("qpbench_controller.c",), SETTABLE, daqp_location)


HIERARCHY_TICK = Flavour(
    "hierarchy", ("qpbench_hierarchy.c", "daqp_hqp_api.h"), HIERARCHY_SETTABLE, daqp_module_location
)


def template_sources(names: tuple[str, ...]) -> dict[str, str]:
    """The hand-written files of ``qpbench/c`` by name."""
    folder = files("qpbench") / "c"
    return {name: (folder / name).read_text() for name in names}
