"""Depth metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from selftof.evaluation.metrics import EvalProtocol, depth_metrics, mean_metrics


def test_perfect_prediction() -> None:
    gt = np.array([[1.0, 2.0], [3.0, 4.0]])
    m = depth_metrics(gt, gt)
    assert m is not None
    assert m["abs_rel"] == 0.0 and m["rmse"] == 0.0 and m["log10"] == 0.0
    assert m["a1"] == m["a2"] == m["a3"] == 1.0


def test_hand_computed_values() -> None:
    gt = np.array([1.0, 2.0])
    pred = np.array([1.5, 2.0])
    m = depth_metrics(pred, gt)
    assert m is not None
    assert m["abs_rel"] == pytest.approx(0.25)  # (0.5/1 + 0) / 2
    assert m["sq_rel"] == pytest.approx(0.125)  # (0.25/1 + 0) / 2
    assert m["rmse"] == pytest.approx(math.sqrt(0.125))
    assert m["rmse_log"] == pytest.approx(math.sqrt(math.log(1.5) ** 2 / 2))
    assert m["log10"] == pytest.approx(math.log10(1.5) / 2)
    assert m["a1"] == pytest.approx(0.5)  # 1.5 > 1.25
    assert m["a2"] == pytest.approx(1.0)  # 1.5 < 1.5625


def test_invalid_ground_truth_and_mask_are_ignored() -> None:
    gt = np.array([1.0, 0.0, np.nan, 20.0, 2.0])
    pred = np.array([1.0, 5.0, 5.0, 5.0, 4.0])
    m = depth_metrics(pred, gt, mask=np.array([True, True, True, True, False]))
    assert m is not None and m["abs_rel"] == 0.0
    assert depth_metrics(pred, np.zeros(5)) is None


def test_median_scaling_removes_a_global_scale() -> None:
    gt = np.array([1.0, 2.0, 3.0])
    m = depth_metrics(gt * 3.0, gt, EvalProtocol(median_scale=True))
    assert m is not None and m["abs_rel"] == pytest.approx(0.0)
    unscaled = depth_metrics(gt * 3.0, gt)
    assert unscaled is not None and unscaled["abs_rel"] == pytest.approx(2.0)


def test_predictions_are_clamped() -> None:
    m = depth_metrics(np.array([100.0]), np.array([5.0]))
    assert m is not None and m["abs_rel"] == pytest.approx(1.0)  # clamped to 10 m


def test_mean_metrics_skips_empty_images() -> None:
    a = depth_metrics(np.array([1.0]), np.array([1.0]))
    b = depth_metrics(np.array([2.0]), np.array([1.0]))
    mean = mean_metrics([a, None, b])
    assert mean["count"] == 2.0
    assert mean["abs_rel"] == pytest.approx(0.5)
