"""Edge-aware smoothness with hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from selftof.losses import smoothness_loss


def test_golden_value_on_a_flat_image() -> None:
    disp = torch.tensor([[1.0, 2.0], [3.0, 4.0]]).reshape(1, 1, 2, 2)
    image = torch.zeros(1, 3, 2, 2)
    # d* = d / 2.5: |dx| = 0.4 everywhere, |dy| = 0.8 everywhere, weights exp(0) = 1.
    assert smoothness_loss(disp, image).item() == pytest.approx(0.4 + 0.8, rel=1e-6)


def test_image_edges_lower_the_weight() -> None:
    disp = torch.tensor([[1.0, 2.0], [3.0, 4.0]]).reshape(1, 1, 2, 2)
    image = torch.tensor([[0.0, 1.0], [0.0, 1.0]]).expand(1, 3, 2, 2)
    # Horizontal image gradient 1 (all channels): x term weighted by exp(-1).
    assert smoothness_loss(disp, image).item() == pytest.approx(0.4 * math.exp(-1) + 0.8, rel=1e-6)


def test_mean_normalisation_makes_it_scale_free() -> None:
    gen = torch.Generator().manual_seed(0)
    disp = torch.rand(2, 1, 8, 8, generator=gen) + 0.1
    image = torch.rand(2, 3, 8, 8, generator=gen)
    torch.testing.assert_close(
        smoothness_loss(disp * 0.01, image), smoothness_loss(disp, image), rtol=1e-4, atol=0
    )
