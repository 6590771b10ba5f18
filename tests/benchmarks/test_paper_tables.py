"""benchmarks/paper_tables.py: the ordering sentences state measured facts, no guessed reason."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import paper_tables


def test_a_failed_ordering_says_its_numbers_and_the_spread_only() -> None:
    checks = [
        paper_tables.Check("a beats b on abs_rel", False, "0.175 vs 0.169", 0.006),
        paper_tables.Check("a beats b on abs_rel at SR 0.2", False, "0.169 vs 0.167", 0.002),
        paper_tables.Check("a beats b on rot (deg)", False, "2.589 vs 2.364", 0.2, abs_rel=False),
        paper_tables.Check("c beats d on abs_rel", True, "0.1 vs 0.2", 0.1),
    ]
    text = paper_tables.ordering_text(checks, 0.004)
    assert "because" not in text and "likely" not in text
    assert "a beats b on abs_rel: 0.175 vs 0.169, beyond the spread" in text
    assert "at SR 0.2: 0.169 vs 0.167, within the spread" in text
    assert "rot (deg): 2.589 vs 2.364." in text  # no spread for degrees: the numbers alone
    assert "Holds: c beats d on abs_rel (0.1 vs 0.2)." in text
