"""The ops the ONNX export traces instead of those ONNX lacks give torch's own results."""

from __future__ import annotations

import pytest
import torch

from selftof.geometry import mms_scale, ms_scale
from selftof.geometry.upsample import guided_filter
from selftof.models.onnx import (
    _ExportableOps,
    _lower_median,
    _lower_nanmedian,
    _solve3,
)


@pytest.mark.parametrize("n", [1, 4, 7, 64])
def test_median_is_torchs_lower_median(n: int) -> None:
    x = torch.randn(3, 5, n, generator=torch.Generator().manual_seed(n))
    torch.testing.assert_close(_lower_median(x, -1), x.median(dim=-1).values, rtol=0, atol=0)
    torch.testing.assert_close(_lower_median(x, 1), x.median(dim=1).values, rtol=0, atol=0)


def test_nanmedian_skips_nan_and_gives_nan_for_an_empty_row() -> None:
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(6, 64, generator=gen)
    x[torch.rand(6, 64, generator=gen) < 0.5] = float("nan")
    x[2] = float("nan")  # a frame with no zone
    x[3, 0], x[3, 1:] = 1.5, float("nan")  # one zone
    x[4, :2], x[4, 2:] = torch.tensor([2.0, 1.0]), float("nan")  # two: the lower one
    want = torch.nanmedian(x, dim=1).values
    got = _lower_nanmedian(x, 1)
    torch.testing.assert_close(got, want, rtol=0, atol=0, equal_nan=True)
    assert torch.isnan(got[2]) and not torch.isnan(got[[0, 1, 3, 4, 5]]).any()
    assert got[3] == 1.5 and got[4] == 1.0


def test_closed_form_solve_matches_torch_on_guided_filter_systems() -> None:
    gen = torch.Generator().manual_seed(0)
    m = torch.randn(500, 3, 3, generator=gen)
    a = m @ m.transpose(-1, -2) * 0.01 + 1e-4 * torch.eye(3)  # windows' covariance + eps
    b = torch.randn(500, 3, 1, generator=gen)
    got = _solve3(a, b)
    assert got.dtype == torch.float32 and got.shape == (500, 3, 1)
    want = torch.linalg.solve(a.double(), b.double()).float()
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_scale_recovery_and_guided_filter_are_unchanged_under_the_export_ops() -> None:
    gen = torch.Generator().manual_seed(1)
    depth = 0.5 + torch.rand(3, 1, 32, 32, generator=gen)
    tof = 1.0 + 2.0 * torch.rand(3, 8, 8, generator=gen)
    valid = torch.rand(3, 8, 8, generator=gen) > 0.3
    valid[1] = False
    image = torch.rand(2, 3, 32, 32, generator=gen)
    src = torch.rand(2, 1, 32, 32, generator=gen)
    plain = [mms_scale(depth, tof, valid), ms_scale(depth, tof, valid)]
    filtered = guided_filter(image, src, 4, 1e-4)
    with _ExportableOps():
        traced = [mms_scale(depth, tof, valid), ms_scale(depth, tof, valid)]
        filtered_traced = guided_filter(image, src, 4, 1e-4)
    for a, b in zip(plain, traced, strict=True):
        torch.testing.assert_close(a.scale, b.scale, rtol=0, atol=0)
        assert torch.equal(a.fallback, b.fallback) and torch.equal(a.n_zones, b.n_zones)
    torch.testing.assert_close(filtered_traced, filtered, rtol=1e-5, atol=1e-5)
