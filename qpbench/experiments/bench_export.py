"""The instance benchmark's test set as files.

``.npz`` problems, diagnostics, and qpbenchmark test-set modules.

``qpbench bench`` exports every instance of its test set (``docs/bench.md``)
so that qpbenchmark runs the same problems (:func:`write_qpbenchmark_modules`
writes one ``qpbenchmark.TestSet`` module per formulation, loading the files).
"""

from __future__ import annotations

import csv
import io
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import qpsolvers

from qpbench.common.files import write_atomic
from qpbench.experiments.test_set import TestInstance


def diagnostics_csv(test_set: list[TestInstance]) -> str:
    """One row per instance.

    Tag, formulation, mu, |E_rcm|, min eig P, rank A, cond W, consistency.
    """
    buffer = io.StringIO()
    fields = [
        "instance",
        "tag",
        "formulation",
        "mu",
        "rcm_error_mm",
        "min_eig_P",
        "rank_A",
        "rows_A",
        "cond_W",
        "eq_residual",
        "consistent",
        "has_reference",
    ]
    writer = csv.DictWriter(buffer, fieldnames=fields)
    writer.writeheader()
    for t in test_set:
        writer.writerow(
            {
                "instance": t.name,
                "tag": t.state.tag,
                "formulation": t.instance.formulation,
                **t.diagnostics,
                "has_reference": t.reference is not None,
            }
        )
    return buffer.getvalue()


def export_test_set(test_set: list[TestInstance], folder: Path) -> None:
    """Each instance as ``folder/<name>.npz``, plus ``diagnostics.csv``.

    Saved by ``qpsolvers.Problem.save``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    for item in test_set:
        item.as_qpsolvers().save(str(folder / f"{item.name}.npz"))
    write_atomic(folder / "diagnostics.csv", diagnostics_csv(test_set))


#: A qpbenchmark test-set module (``qpbenchmark FILE.py run``), filled by
#: :func:`write_qpbenchmark_modules`.
TEST_SET_MODULE = '''"""A qpbenchmark test set, written by `qpbench bench` (docs/bench.md).

{description}

    pip install "qpbench[qpbenchmark]"
    qpbenchmark {stem}.py --results-path results.csv run --solver daqp --settings default --author NAME

The instances are qpsolvers Problem files in instances/ beside this file.
"""

from pathlib import Path
from typing import Iterator

import qpbenchmark

#: The test set's instances, files instances/NAME.npz.
INSTANCES = {names}


class {class_name}(qpbenchmark.TestSet):
    """{title}."""

    @property
    def description(self) -> str:
        return {description_literal}

    @property
    def title(self) -> str:
        return {title!r}

    @property
    def sparse_only(self) -> bool:
        return False

    def __iter__(self) -> Iterator[qpbenchmark.Problem]:
        folder = Path(__file__).resolve().parent / "instances"
        for name in INSTANCES:
            yield qpbenchmark.Problem.load(str(folder / f"{{name}}.npz"))
'''  # noqa: E501 (the generated module's shell command is one line, to be copied as is)


def qpbenchmark_class_name(stem: str) -> str:
    """The class qpbenchmark looks for in ``STEM.py`` (its ``load_test_set``).

    The stem in TitleCase.
    """
    return stem.title().replace("_", "")


def write_qpbenchmark_modules(
    out: Path, problem: str, test_set: list[TestInstance]
) -> dict[str, Any]:
    """``out/qpbench_PROBLEM.py`` and ``out/qpbench_PROBLEM_no_reference.py``.

    The first holds the instances with a reference solution.

    Each is a ``qpbenchmark.TestSet`` subclass loading ``out/instances/*.npz``.
    Returns the module names and their instance counts (for the report).
    """
    base = "qpbench_" + "".join(c if c.isalnum() else "_" for c in problem.lower())
    written: dict[str, Any] = {}
    for key, stem, chosen, what in (
        (
            "reference",
            base,
            [t for t in test_set if t.reference is not None],
            "with a reference solution",
        ),
        (
            "no_reference",
            f"{base}_no_reference",
            [t for t in test_set if t.reference is None],
            "without a reference solution (mostly infeasible: the paper formulation off the "
            "trocar)",
        ),
    ):
        title = f"qpbench {problem}, {what.split(' (')[0]}"
        description = (
            f"Instances of the QP (22) of Hu et al. on the {problem} scenario, every formulation, "
            f"{what}: {len(chosen)} of {len(test_set)}."
        )
        literal = (
            "(\n"
            + "".join(
                f"            {chunk!r}\n"
                for chunk in textwrap.wrap(description, 70, drop_whitespace=False)
            )
            + "        )"
        )
        text = TEST_SET_MODULE.format(
            title=title,
            description=textwrap.fill(f"{title}. {description}", 99),
            description_literal=literal,
            stem=stem,
            class_name=qpbenchmark_class_name(stem),
            names="(\n" + "".join(f"    {t.name!r},\n" for t in chosen) + ")",
        )
        write_atomic(out / f"{stem}.py", text)
        written[key], written[f"{key}_count"] = f"{stem}.py", len(chosen)
    return written


def load_test_set(folder: Path) -> dict[str, qpsolvers.Problem]:
    """The exported instances of ``folder``, by name, as qpsolvers problems."""
    return {p.stem: qpsolvers.Problem.load(str(p)) for p in sorted(Path(folder).glob("*.npz"))}


def diagnostics_summary(test_set: list[TestInstance]) -> str:
    """One line per formulation: consistent share, rank, cond W range, min eig P."""
    parts = []
    for formulation in sorted({t.instance.formulation for t in test_set}):
        group = [t.diagnostics for t in test_set if t.instance.formulation == formulation]
        consistent = 100 * np.mean([d["consistent"] for d in group])
        cond = [d["cond_W"] for d in group]
        parts.append(
            f"{formulation}: {consistent:.0f}% consistent equalities, cond W "
            f"{min(cond):.1e}-{max(cond):.1e}, min eig P >= "
            f"{min(d['min_eig_P'] for d in group):.1e}"
        )
    return "; ".join(parts)
