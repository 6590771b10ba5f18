"""benchmarks/keep_signals.py: the falls are shares of the start, and each rule's choice needs
a fall of at least the bar, and the hold-out not worse where the rule reads it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import keep_signals


def _row(name: str, holdout: tuple[float, float], loss: float, masked: float) -> dict:
    return {
        "session": name,
        "holdout": holdout,
        "truth": -0.05,
        "signals": {},
        "triplets": 12,
        "falls": {"loss": (loss, 0.001), "masked": (masked, 0.002)},
    }


def test_the_fall_is_a_share_of_the_start_with_its_standard_error() -> None:
    signals = {"start_loss": [0.10, 0.10], "last_loss": [0.098, 0.096]}
    mean, se = keep_signals.fall(signals, "loss")
    assert mean == pytest.approx(0.03)
    assert se == pytest.approx(0.01)
    _, unknown = keep_signals.fall({"start_loss": [0.1], "last_loss": [0.09]}, "loss")
    assert unknown == float("inf")


def test_each_rule_keeps_the_last_only_with_the_hold_out_and_the_bar() -> None:
    table = keep_signals.markdown(
        [
            _row("a", (0.07, 0.05), 0.008, 0.026),  # the masked signal alone clears the bar
            _row("b", (0.04, 0.05), 0.03, 0.03),  # the hold-out got worse
            _row("d", (0.04, 0.03), 0.03, 0.003),  # under the bar
            {
                **_row("e", (0.04, 0.03), 0.03, 0.03),
                "falls": {"loss": (0.03, 0.02), "masked": (0.03, 0.02)},
            },
            {"session": "c", "holdout": (None, None), "truth": 0.0, "signals": None},
        ]
    )
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines()[2:]}
    assert rows["a"].endswith("| start | last | last |")  # 2.6 % ± 0.2 %: sure
    assert "+0.80% ± 0.10%" in rows["a"] and "+2.60% ± 0.20%" in rows["a"]
    assert rows["b"].endswith("| start | last | last |")  # the masked rules ignore the hold-out
    assert rows["d"].endswith("| last | start | start |")
    assert rows["e"].endswith("| last | last | start |")  # 3 % ± 2 %: not two errors
    assert "start (no step)" in rows["c"]
