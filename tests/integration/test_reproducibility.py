"""Short runs reproduce stored runs bit for bit: the robot's motion and the summary.

``tests/data/reference_summaries.json`` was written by the code that produced
the committed reference results (commit 4bb7b8b): for each run the SHA-256 of
its measured q, qdot, commanded qdot and status series, and its summary
(every key but wall-clock timings).  A refactoring that changes the motion or
any metric of these runs, even in the last bit, fails here.  (One stored
summary was rewritten since, with its reason in its ``note``: the circle's
metric X_d is now the controller's, one formula, in the 13th digit; its
motion is still the old code's, bit for bit.)  Regenerate the file only for a
change that is meant to alter the numbers, and say so in the commit.

Bit for bit holds on the CPU model that recorded the file (:data:`RECORDED_ON`):
on another one (an AMD EPYC, say) numpy's and the solvers' vector kernels
round some products differently, in the last bits.  There the series hash is
not comparable, and the summary must match to :data:`RELATIVE` instead (the
largest difference seen on an AMD EPYC was 2e-14), which still catches any
change of the motion beyond rounding.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import qpbench
from qpbench.sim.metrics import TIMING_KEYS
from qpbench.experiments.environment import cpu_model

#: The CPU model whose runs the stored hashes and summaries are (the machine of commit 4bb7b8b).
RECORDED_ON = "Intel(R) Xeon(R) Processor"
#: Relative tolerance of the summaries on another CPU model.
RELATIVE = 1e-9

CASES = json.loads(
    (Path(__file__).resolve().parents[1] / "data" / "reference_summaries.json").read_text()
)


@pytest.mark.parametrize(
    "case", CASES, ids=[f"{c['problem']}-{c['backend']}-{c['plant']}" for c in CASES]
)
def test_short_run_reproduces_its_stored_summary(case):
    backend = qpbench.backend(case["backend"], **case["settings"])
    result = qpbench.run(
        case["problem"],
        backend,
        plant=case["plant"],
        duration=case["duration"],
        seed=case["seed"],
        formulation=case["formulation"],
    )
    same_cpu = cpu_model() == RECORDED_ON
    if same_cpu:
        digest = hashlib.sha256()
        for key in ("q", "qdot", "qdot_cmd", "status"):
            digest.update(np.ascontiguousarray(result.series[key]).tobytes())
        assert digest.hexdigest() == case["series_sha256"], (
            "the closed loop's motion differs from the stored run"
        )
    summary = {k: v for k, v in result.summary.items() if k not in TIMING_KEYS}
    stored = case["summary"]
    differing = {
        k: (stored[k], summary.get(k))
        for k in stored
        if not _equal(stored[k], summary.get(k), same_cpu)
    }
    assert not differing, f"summary differs from the stored one: {differing}"


def _equal(stored, value, exact: bool) -> bool:
    """Equal values; floats within :data:`RELATIVE` unless ``exact``."""
    if exact or not (isinstance(stored, float) and isinstance(value, float)):
        return stored == value
    return value == pytest.approx(stored, rel=RELATIVE, abs=1e-300)
