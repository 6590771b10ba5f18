"""benchmarks/finetune_study.py: the table names the weights each fine-tune kept, and the true
abs_rel of the candidates it did not keep."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import finetune_study


def _result(name: str, kept: str, after: float, **scored: float) -> dict:
    step = 0 if kept == "start" else 300
    return {
        "session": name,
        "before": {"abs_rel": 0.1, "holdout_abs_rel": 0.05},
        "after": {"abs_rel": after, "holdout_abs_rel": 0.05},
        "selection": {"kept": True, "kept_weights": kept, "best": {"step": step}},
        **{k: {"abs_rel": v} for k, v in scored.items()},
    }


def test_the_table_names_the_kept_weights_and_scores_the_others() -> None:
    table = finetune_study.markdown(
        [
            _result("a", "start", 0.1, last=0.09, blend=0.095),
            _result("b", "blend", 0.092, last=0.12),
            _result("c", "last", 0.08, blend=0.085),
        ],
        300,
    )
    rows = table.splitlines()
    assert rows[0].endswith("| kept step | candidates not kept |")
    assert rows[2].endswith("| 0 | 0.0900 (-10.0%); blend 0.0950 (-5.0%) |")
    assert "| -8.0% |" in rows[3] and rows[3].endswith("| blend of 0 and 300 | 0.1200 (+20.0%) |")
    assert rows[4].endswith("| 300 | blend 0.0850 (-15.0%) |")
    assert rows[5].startswith("| **mean** | | | **-9.3%** |")
