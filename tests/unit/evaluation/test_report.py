"""Result rows, the error-against-depth accumulator and the text, CSV forms."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from selftof.errors import UsageError
from selftof.evaluation.metrics import METRIC_NAMES, EvalProtocol
from selftof.evaluation.report import DepthBinErrors, MetricRow, format_table, rows_to_csv


def _metrics(abs_rel: float) -> dict[str, float]:
    return {name: abs_rel if name not in ("a1", "a2", "a3") else 0.9 for name in METRIC_NAMES}


def test_depth_bins_average_pixels_per_ground_truth_bin() -> None:
    bins = DepthBinErrors([0.0, 1.0, 2.0, 3.0])
    gt = np.array([1.1, 1.2, 2.6, 0.0, 20.0])
    pred = np.array([1.1, 1.8, 2.6, 5.0, 5.0])
    bins.add(pred, gt, EvalProtocol())
    bins.add(np.array([2.0]), np.array([1.0]), EvalProtocol())  # 1.0 falls in [1, 2)
    np.testing.assert_array_equal(bins.pixels, [0, 3, 1])
    values = bins.abs_rel()
    assert np.isnan(values[0])
    assert values[1] == pytest.approx((0.0 + 0.6 / 1.2 + 1.0) / 3)
    assert values[2] == 0.0
    assert bins.to_dict()["abs_rel"][0] is None
    with pytest.raises(UsageError, match="increasing"):
        DepthBinErrors([0.0, 0.0, 1.0])


def test_depth_bins_clamp_like_the_protocol() -> None:
    bins = DepthBinErrors([0.0, 5.0, 10.0])
    bins.add(np.array([100.0]), np.array([5.0]), EvalProtocol())
    assert bins.abs_rel()[1] == pytest.approx(1.0)  # clamped to 10 m


def test_table_is_laid_out_like_the_paper() -> None:
    rows = [
        MetricRow("nearest", "nearest", True, 0.0, "all", 10, _metrics(0.0701)),
        MetricRow("selftof", "monodepth2 (median-scaled)", False, 0.0, "all", 10, _metrics(0.15)),
        MetricRow("nearest", "nearest", True, 0.4, "out_of_zone", 0, None),
    ]
    text = format_table(rows, "title line")
    lines = text.splitlines()
    assert lines[0] == "title line"
    assert "lower is better" in lines[1] and "higher is better" in lines[1]
    header = lines[2]
    assert header.split()[:5] == ["method", "SA", "SR", "pixels", "frames"]
    assert header.split()[5:] == list(METRIC_NAMES)
    nearest = lines[4]
    assert nearest.split()[:5] == ["nearest", "Yes", "0.0", "all", "10"]
    assert "0.070" in nearest and "0.900" in nearest
    # Values sit right-aligned under their column names.
    assert header.index("abs_rel") + len("abs_rel") == nearest.index("0.070") + len("0.070")
    assert "monodepth2 (median-scaled)  No" in lines[5]
    assert lines[6].startswith("---")  # a rule between (rate, region) groups
    assert lines[7].split()[:5] == ["nearest", "Yes", "0.4", "out-of-zone", "0"]
    assert lines[7].split()[5:] == ["-"] * len(METRIC_NAMES)


def test_csv_round_trips() -> None:
    rows = [
        MetricRow("guided", "guided", True, 0.2, "in_zone", 4, _metrics(0.05)),
        MetricRow("guided", "guided", True, 0.2, "out_of_zone", 0, None),
    ]
    records = list(csv.DictReader(io.StringIO(rows_to_csv(rows))))
    assert records[0]["method"] == "guided" and records[0]["region"] == "in_zone"
    assert float(records[0]["abs_rel"]) == 0.05 and records[0]["median_scaled"] == "False"
    assert records[1]["abs_rel"] == "" and records[1]["frames"] == "0"
    assert rows[1].to_dict()["a1"] is None


def _row(method: str, rate: float, region: str, abs_rel: float | None) -> MetricRow:
    metrics = None if abs_rel is None else _metrics(abs_rel)
    return MetricRow(method, method, True, rate, region, 3, metrics)


def test_best_classic_takes_the_lowest_classic_row_per_rate_and_region() -> None:
    from selftof.evaluation.report import best_classic, format_best_classic

    rows = [
        _row("selftof", 0.0, "all", 0.08),
        _row("nearest", 0.0, "all", 0.12),
        _row("guided@r3,eps0.1", 0.0, "all", 0.10),
        _row("bilinear", 0.0, "all", 0.11),
        _row("selftof", 0.4, "out_of_zone", 0.20),
        _row("nearest", 0.4, "out_of_zone", 0.16),
        _row("bilinear", 0.4, "out_of_zone", None),
    ]
    best = best_classic(rows, ["nearest", "bilinear", "guided@r3,eps0.1"])
    assert [(b.drop_rate, b.region, b.method) for b in best] == [
        (0.0, "all", "guided@r3,eps0.1"),
        (0.4, "out_of_zone", "nearest"),
    ]
    assert best[0].ratios == {"selftof": pytest.approx(0.8)}
    assert best[1].ratios == {"selftof": pytest.approx(1.25)}
    text = format_best_classic(best, {"selftof": "default model"})
    assert "SR 0.0, all: guided@r3,eps0.1 (abs_rel 0.1000)" in text
    assert "default model 1.250x" in text
    assert best_classic([_row("selftof", 0.0, "all", 0.1)], ["nearest"]) == []
