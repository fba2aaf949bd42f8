"""The README's recommendation table: generated from the committed results, never typed in."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qpbench.report import recommendation

ROOT = Path(__file__).resolve().parents[2]


def test_the_readme_table_is_what_the_committed_results_give():
    readme = (ROOT / "README.md").read_text()
    table = recommendation.markdown(recommendation.recommendation(ROOT / "results"))
    assert recommendation.splice(readme, table) == readme, (
        "README.md's recommendation table differs from the committed results: run "
        "python -m qpbench.report.recommendation README.md results"
    )


def _folder(root: Path, name: str, config: dict, summary: list) -> None:
    (root / name).mkdir(parents=True)
    (root / name / "config.json").write_text(json.dumps(config))
    (root / name / "summary.json").write_text(json.dumps(summary))


def test_rows_join_stress_sweep_and_perf(tmp_path):
    _folder(tmp_path, "sweep-a", {"formulation": "hierarchy"},
            [{"backend": "h", "runs": 10, "clean_pct": 100.0}])  # fmt: skip
    _folder(tmp_path, "sweep-b", {"formulation": "projected"},
            [{"backend": "p", "runs": 10, "clean_pct": 40.0}])  # fmt: skip
    safe, unsafe = {"safe": True}, {"safe": False, "verdict": "plant"}
    stress = {
        "hierarchy": {"fast": {"h": safe}, "payload": {"h": unsafe}},
        "projected": {
            "fast": {"p": {"safe": False, "verdict": "controller"}},
            "payload": {"p": unsafe},
        },
    }
    (tmp_path / "stress").mkdir()
    (tmp_path / "stress" / "stress.json").write_text(json.dumps(stress))
    perf = {"formulation": "hierarchy", "cpu": "Test CPU",
            "rows": [{"backend": "h", "tick_median_us": 17.0, "tick_p99_us": 40.0}]}  # fmt: skip
    (tmp_path / "perf-sinusoid-hierarchy.json").write_text(json.dumps(perf))
    rows = recommendation.recommendation(tmp_path)
    assert [(r["backend"], r["safe"], r["scenarios"], r["plant"]) for r in rows] == [
        ("h", 1, 2, 1),
        ("p", 0, 2, 1),
    ]
    text = recommendation.markdown(rows)
    assert "| `h` (hierarchy) | 1 of 2 (+1 plant-limited) | 100.0 % of 10 | 17.0 / 40.0 |" in text
    assert "| `p` (projected) | 0 of 2 (+1 plant-limited) | 40.0 % of 10 | not timed |" in text
    assert "Timed on Test CPU" in text


def test_splice_replaces_only_the_marked_block_and_names_missing_markers():
    text = f"a\n{recommendation.BEGIN}\nold\n{recommendation.END}\nb\n"
    assert recommendation.splice(text, "new") == (
        f"a\n{recommendation.BEGIN}\nnew\n{recommendation.END}\nb\n"
    )
    with pytest.raises(ValueError, match="markers"):
        recommendation.splice("no markers", "new")
