"""The protocol's pixel selection and per-image median scale, as helpers."""

from __future__ import annotations

import numpy as np
import pytest

from selftof.evaluation.metrics import (
    EvalProtocol,
    depth_metrics,
    evaluated_pixels,
    median_scale_factor,
)
from selftof.geometry.errors import ShapeError


def test_evaluated_pixels_follow_the_protocol() -> None:
    gt = np.array([0.0, 0.005, 1.0, 12.0, np.nan, 2.0])
    pred = np.array([1.0, 1.0, 1.0, 1.0, 1.0, np.nan])
    np.testing.assert_array_equal(
        evaluated_pixels(pred, gt), [False, False, True, False, False, False]
    )
    mask = np.array([True, True, False, True, True, True])
    assert not evaluated_pixels(pred, gt, mask=mask).any()
    with pytest.raises(ShapeError, match="shape"):
        evaluated_pixels(pred[:2], gt)


def test_median_scale_factor_is_the_protocols_scale() -> None:
    gt = np.array([1.0, 2.0, 4.0, 0.0])
    pred = np.array([0.5, 3.0, 1.0, 9.0])  # median 1.0 over the three valid pixels
    assert median_scale_factor(pred, gt) == pytest.approx(2.0)
    assert median_scale_factor(pred, np.zeros(4)) is None
    assert median_scale_factor(-np.ones(4), gt) is None
    # Scaling by it first equals the protocol's own median scaling, to the last bit.
    factor = median_scale_factor(pred, gt)
    assert factor is not None
    by_hand = depth_metrics(pred * factor, gt)
    by_protocol = depth_metrics(pred, gt, EvalProtocol(median_scale=True))
    assert by_hand == by_protocol
