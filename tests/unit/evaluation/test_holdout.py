"""The zone hold-out: which zones are hidden, and how a prediction is scored on them."""

from __future__ import annotations

import numpy as np
import pytest

from selftof.errors import UsageError
from selftof.evaluation.holdout import (
    MIN_VALID_ZONES,
    HoldoutConfig,
    HoldoutRow,
    HoldoutScore,
    format_holdout_table,
    hidden_zones,
    holdout_errors,
)


def _valid(n: int = 5) -> np.ndarray:
    rng = np.random.default_rng(1)
    valid = rng.random((n, 8, 8)) > 0.2
    valid[0] = False
    valid[0, 0, : MIN_VALID_ZONES - 1] = True  # too few to hide any
    return valid


def test_hidden_zones_are_a_seeded_share_of_the_valid_ones() -> None:
    valid = _valid()
    rows = np.arange(10, 15)
    hidden = hidden_zones(valid, rows, 0.25, seed=3)
    assert not (hidden & ~valid).any()
    assert not hidden[0].any()
    for i in range(1, 5):
        n = int(valid[i].sum())
        assert hidden[i].sum() == max(1, round(0.25 * n))
    # The same (seed, row) hides the same zones whatever the batch; another seed others.
    again = hidden_zones(valid[2:3], rows[2:3], 0.25, seed=3)
    np.testing.assert_array_equal(again[0], hidden[2])
    assert (hidden_zones(valid, rows, 0.25, seed=4) != hidden).any()
    # Never every zone of a frame.
    most = hidden_zones(valid, rows, 0.99, seed=3)
    assert ((valid & ~most).reshape(5, -1).any(axis=1)).all()


def test_a_prediction_is_scored_on_its_dominant_peak_over_each_hidden_zone() -> None:
    reading = np.full((1, 2, 2), 2.0)
    reading[0, 1, 1] = 3.0
    hidden = np.array([[[True, False], [False, True]]])
    exact = np.kron(reading[0], np.ones((32, 32)))[None]
    err, seen = holdout_errors(exact, reading, hidden, HoldoutConfig())
    np.testing.assert_allclose(err, 0.0, atol=0.03)  # bin centres of 4 cm bins
    np.testing.assert_allclose(seen, [2.0, 3.0])
    far = exact * 1.1
    far[0, 0, 0] = 0.5  # one stray pixel outside the zone's peak is not counted
    score = HoldoutScore()
    score.add(far, reading, hidden, HoldoutConfig())
    summary = score.summary()
    assert summary is not None and summary["zones"] == 2 and summary["frames"] == 1
    assert summary["abs_rel"] == pytest.approx(0.1, abs=0.015)
    # A hidden zone without predicted depth is missing, not scored.
    blank = far.copy()
    blank[0, 32:, 32:] = np.nan
    score = HoldoutScore()
    score.add(blank, reading, hidden, HoldoutConfig())
    partial = score.summary()
    assert partial is not None and (partial["zones"], partial["missing"]) == (1, 1)
    assert partial["abs_rel"] == pytest.approx(0.1, abs=0.015)
    table = format_holdout_table([HoldoutRow("m", "method m", summary)], HoldoutConfig())
    assert "method m" in table and "25%" in table


def test_nonsense_shares_are_refused() -> None:
    for share in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(UsageError):
            HoldoutConfig(share=share)
