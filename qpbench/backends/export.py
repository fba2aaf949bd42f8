"""``qpbench export-controller``: a compiled tick as standalone C, for a loop without Python.

See ``docs/deploy.md``.
"""

from __future__ import annotations

import sysconfig
from pathlib import Path
from typing import TYPE_CHECKING

from qpbench.backends.c_sources import (
    DAQP_HQP_VERSION,
    EXPORT_EXTRAS,
    HIERARCHY_TICK,
    QP_TICK,
    DaqpLocation,
    Flavour,
    template_sources,
)
from qpbench.backends.compiled_tick import generate, hierarchy_problem

if TYPE_CHECKING:
    from qpbench.model.problem import Problem


#: The compiled tick of each exportable solver: ``--solver`` of ``qpbench export-controller``.
EXPORTS = {"daqp": QP_TICK, "daqp-hqp": HIERARCHY_TICK}


def export_controller(
    problem: "Problem", out: Path, solver: str = "daqp", accuracy: float | None = None
) -> list[Path]:
    """Write the standalone controller of ``problem`` into ``out``.

    Sources, header, driver, Makefile.

    ``solver`` is ``daqp`` (the QP of ``problem``'s formulation, casadi's
    DAQP) or ``daqp-hqp`` (the strict hierarchy: the ``hierarchy`` formulation
    of ``problem``, the ``daqp`` package's DAQP).  The problem's constants
    are baked in (``qpbench_controller_new`` needs nothing else); the
    Makefile's ``DAQP_INCLUDE`` and ``DAQP_LDLIBS`` default to the DAQP
    that qpbench links (:func:`makefile`).  ValueError for another solver,
    or for formulation ``paper`` with ``daqp``, whose rank-deficient
    equalities casadi's DAQP cannot reduce (every tick would fail).
    Returns the files.
    """
    from qpbench.common.files import write_atomic

    if solver not in EXPORTS:
        raise ValueError(
            f"no compiled controller for solver {solver!r}: choose {' or '.join(EXPORTS)} "
            "(docs/deploy.md)"
        )
    flavour = EXPORTS[solver]
    if flavour is HIERARCHY_TICK:
        problem = hierarchy_problem(problem)
    elif problem.formulation == "paper":
        raise ValueError(
            "formulation 'paper': its equality rows are linearly dependent (rank 14 of 15), which "
            "the DAQP the controller links cannot reduce, so every tick would fail; export "
            "'projected' or 'condensed' (docs/deploy.md)"
        )
    daqp = flavour.locate()
    sources = {
        **generate(problem, bake=True, accuracy=accuracy),
        **flavour.sources(),
        **template_sources(EXPORT_EXTRAS),
    }
    sources["Makefile"] = makefile(sources["Makefile"], flavour, daqp)
    out.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        write_atomic(out / name, text)
    return [out / name for name in sources]


def makefile(template: str, flavour: Flavour, daqp: DaqpLocation) -> str:
    """The export's Makefile: the flavour's template file and the DAQP it links by default.

    casadi's DAQP links as ``-ldaqp`` with its headers; the ``daqp``
    package's DAQP is its Python extension module, whose references to
    Python are met by linking libpython (``docs/deploy.md``; ``make DAQP_SRC=``
    compiles DAQP's own sources instead).
    """
    include: Path | str | None
    if flavour is QP_TICK:
        include, lib, ldlibs = daqp.include, daqp.lib, "-L$(DAQP_LIB) -ldaqp -Wl,-rpath,$(DAQP_LIB)"
        release, origin = "casadi's DAQP (0.5)", f"casadi's, {daqp.lib}"
    else:
        libdir = sysconfig.get_config_var("LIBDIR")
        libpython = f"python{sysconfig.get_config_var('LDVERSION')}"
        include, lib = ".", daqp.lib
        ldlibs = (
            f"$(DAQP_LIB)/{Path(daqp.flags[0]).name} -Wl,-rpath,$(DAQP_LIB) -L{libdir} "
            f"-l{libpython} -Wl,-rpath,{libdir}"
        )
        release, origin = f"DAQP {DAQP_HQP_VERSION}x", daqp.identity
    headers = " ".join(name for name in flavour.template if name.endswith(".h"))
    values = {
        "CONTROLLER": flavour.template[0].removesuffix(".c"),
        "DAQP_INCLUDE": str(include),
        "DAQP_LIB": str(lib),
        "DAQP_LDLIBS": ldlibs,
        "HEADERS": headers,
        "DAQP_RELEASE": release,
        "DAQP_ORIGIN": origin,
    }
    for key, value in values.items():
        template = template.replace(f"@{key}@", value)
    return template
