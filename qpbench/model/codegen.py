"""Compile a CasADi function to C once, and call it through ctypes.

A call of a ``casadi.Function`` from Python converts every argument and
result to ``DM`` (tens of microseconds for the dozen outputs of problem
(22)); the generated C code called with preallocated buffers takes a few.
:func:`compile_function` generates the C source, compiles it with the
system's C compiler into a cache folder keyed by the source's hash, and
returns a :class:`CompiledFunction`.  Without a compiler it warns and falls
back to :class:`SXFunction`, which evaluates the same graph in CasADi's
virtual machine: same results, slower.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

_double_p = ctypes.POINTER(ctypes.c_double)


def cache_dir() -> Path:
    """Where compiled functions are kept (``$QPBENCH_CACHE`` or ``~/.cache/qpbench``)."""
    return Path(os.environ.get("QPBENCH_CACHE", Path.home() / ".cache" / "qpbench"))


class FlatEvaluator:
    """Shared layout: the inputs are 1-D float arrays; all outputs land in one flat buffer.

    ``offsets[i]`` and ``shapes[i]`` locate output ``i`` (column-major) in the buffer.
    ``structure[name]`` is the boolean mask of the entries of output ``name``
    that are not structurally zero (zero for every input) in the function as
    given to :func:`compile_function`, before it was densified.
    """

    def __init__(
        self, function: ca.Function, structure: dict[str, np.ndarray] | None = None
    ) -> None:
        self.function = function
        #: What the function is specific to, set by its maker (e.g.
        #: :func:`qpbench.model.problem.qp_key`).
        self.key: object = None
        self.structure = structure if structure is not None else nonzero_structure(function)
        self.names = [function.name_out(i) for i in range(function.n_out())]
        self.shapes = [
            (function.size1_out(i), function.size2_out(i)) for i in range(function.n_out())
        ]
        sizes = [r * c for r, c in self.shapes]
        self.offsets = [
            0,
            *np.cumsum(sizes).tolist(),
        ]  # Python ints: numpy ints make slicing slower
        self.out = np.zeros(self.offsets[-1])
        #: name -> (start, stop, shape): output ``name`` is ``buffer[start:stop]``, reshaped
        #: column-major to ``shape`` for a matrix (``shape`` None for a vector).
        self.spans = {
            name: (start, start + r * c, None if c == 1 else (r, c))
            for name, (r, c), start in zip(self.names, self.shapes, self.offsets)
        }
        #: Compiled ticks built on this function, by flavour name (set by
        #: :func:`qpbench.backends.compiled_tick.build`, which also takes stand-ins without it).
        self.tick_libraries: dict[str, Path] = {}

    def __call__(self, *inputs: np.ndarray | float) -> np.ndarray:  # pragma: no cover - abstract
        """Evaluate at ``inputs``; returns :attr:`out` (overwritten by the next call)."""
        raise NotImplementedError


def span_view(flat: np.ndarray, span: tuple[int, int, tuple[int, int] | None]) -> np.ndarray:
    """The array at ``span`` (an entry of :attr:`FlatEvaluator.spans`) as a view into ``flat``."""
    start, stop, shape = span
    return (
        flat[start:stop] if shape is None else flat[start:stop].reshape(shape[1], shape[0]).T
    )  # column-major


class CompiledFunction(FlatEvaluator):
    """A CasADi function compiled to a shared library, called through ctypes."""

    def __init__(
        self, function: ca.Function, library: Path, structure: dict[str, np.ndarray] | None = None
    ) -> None:
        super().__init__(function, structure)
        self.library = ctypes.CDLL(str(library))
        self.entry = getattr(self.library, function.name())
        self.entry.restype = ctypes.c_int
        self.entry.argtypes = [ctypes.POINTER(_double_p)] * 2 + [
            ctypes.c_void_p,
            _double_p,
            ctypes.c_int,
        ]
        self.inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.work = np.zeros(max(function.sz_w(), 1))
        self.iwork = np.zeros(max(function.sz_iw(), 1), dtype=np.int64)
        self.arg = (_double_p * max(function.sz_arg(), 1))(
            *[a.ctypes.data_as(_double_p) for a in self.inputs]
        )
        out_ptrs = [self.out[start:].ctypes.data_as(_double_p) for start in self.offsets[:-1]]
        self.res = (_double_p * max(function.sz_res(), 1))(*out_ptrs)
        self._args = (
            self.arg,
            self.res,
            self.iwork.ctypes.data,
            self.work.ctypes.data_as(_double_p),
            0,
        )

    def __call__(self, *inputs: np.ndarray | float) -> np.ndarray:
        """Evaluate; returns :attr:`out` (overwritten by the next call: copy it to keep it)."""
        for buffer, value in zip(self.inputs, inputs):
            buffer[:] = value
        if self.entry(*self._args) != 0:
            raise RuntimeError(f"compiled CasADi function {self.function.name()} failed")
        return self.out


class SXFunction(FlatEvaluator):
    """Fallback evaluator in CasADi's virtual machine, with the same interface."""

    def __call__(self, *inputs: np.ndarray | float) -> np.ndarray:
        values = self.function(*inputs)
        values = values if isinstance(values, (list, tuple)) else [values]
        for v, start, end in zip(values, self.offsets[:-1], self.offsets[1:]):
            self.out[start:end] = np.asarray(v).ravel(order="F")
        return self.out


def nonzero_structure(function: ca.Function) -> dict[str, np.ndarray]:
    """Per output name, the mask of its structurally nonzero entries (CasADi's sparsity pattern)."""
    return {
        function.name_out(i): np.array(ca.DM(function.sparsity_out(i), 1).full()) != 0
        for i in range(function.n_out())
    }


def densified(function: ca.Function) -> ca.Function:
    """The same function with dense outputs, so that the C code writes every entry."""
    inputs = function.sx_in()
    outputs = [ca.densify(o) for o in function.call(inputs)]
    return ca.Function(function.name(), inputs, outputs, function.name_in(), function.name_out())


def compile_function(function: ca.Function, compile: bool = True) -> FlatEvaluator:
    """Generated, compiled and cached C for ``function``; SX evaluation as fallback."""
    structure = nonzero_structure(function)
    function = densified(function)
    if not compile:
        return SXFunction(function, structure)
    source = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    source.add(function)
    code = source.dump()
    digest = hashlib.sha256(code.encode()).hexdigest()[:16]
    library = cache_dir() / f"{function.name()}_{digest}.so"
    if not library.exists():
        compiler = find_compiler()
        if compiler is None:
            warnings.warn(
                f"no C compiler found: evaluating {function.name()} with CasADi's SX virtual "
                "machine (slower)",
                stacklevel=2,
            )
            return SXFunction(function, structure)
        try:
            _build(code, library, compiler)
        except (OSError, subprocess.CalledProcessError) as exc:
            warnings.warn(
                f"compiling {function.name()} failed ({exc}); falling back to SX evaluation",
                stacklevel=2,
            )
            return SXFunction(function, structure)
    return CompiledFunction(function, library, structure)


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC``, else ``cc`` or ``gcc`` on the PATH; None if there is none."""
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def _build(code: str, library: Path, compiler: str) -> None:
    """Compile ``code`` into ``library`` atomically (safe with concurrent processes)."""
    build_library({"f.c": code}, library, compiler)


def build_library(
    files: dict[str, str], library: Path, compiler: str, flags: tuple[str, ...] = ()
) -> None:
    """Compile the C sources ``files`` into the shared ``library`` atomically.

    ``files``: name -> text; headers too.

    ``flags`` (include folders, libraries to link) follow the sources on the
    command line.  The library is written in a temporary folder beside it and
    renamed, so concurrent processes never load a partial file.
    """
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        for name, text in files.items():
            (Path(tmp) / name).write_text(text)
        sources = [str(Path(tmp) / name) for name in files if name.endswith(".c")]
        so_file = Path(tmp) / library.name
        subprocess.run(
            [compiler, "-O2", "-shared", "-fPIC", *sources, "-o", str(so_file), *flags],
            check=True,
            capture_output=True,
        )
        os.replace(so_file, library)
