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


@pytest.mark.parametrize(
    ("last", "blend", "kept"),
    [
        ((0.09, 0.02), (0.05, 0.01), "last"),  # both confirmed: the larger fall
        ((0.025, 0.025), (0.035, 0.006), "blend"),  # the last's triplets disagree
        ((-0.01, 0.001), (0.004, 0.001), "start"),  # the blend under the 1 % bar
    ],
)
def test_with_the_blend_the_confirmed_candidate_with_the_larger_fall_is_kept(
    last: tuple[float, float], blend: tuple[float, float], kept: str
) -> None:
    assert keep_signals.keeps({"last": last, "blend": blend}) == kept
    row = {**_row("s", (0.05, 0.06), 0.0, last[0]), "blend_fall": blend, "blend_truth": -0.04}
    row["falls"]["masked"] = last
    table = keep_signals.markdown([row, {"session": "c", "holdout": (None, None), "signals": None}])
    rows = table.splitlines()
    change = {"last": "-5.0%", "blend": "-4.0%", "start": "+0.0%"}[kept]
    assert rows[2].endswith(f"| -4.0% | {kept} | {change} |")
    assert rows[3].endswith("| start (no step) | 0.0% |")
    mean = {"last": "-2.5%", "blend": "-2.0%", "start": "+0.0%"}[kept]
    assert rows[4].startswith("| **mean**") and f"**{mean}**" in rows[4]
