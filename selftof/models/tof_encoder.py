"""ToF encoders at the zone grid: dense (SelfToF) and submanifold (SelfToF*).

Both run entirely at the R x C zone grid, without striding (SelfToF, Sec. III-B and the published
code): a 1x1 conv to 64 channels + BN + ReLU, then four stages of [1x1 conv + BN + ReLU, padded 3x3
conv + ELU] with 64, 128, 256 and 512 output channels. The five outputs (64, 64, 128, 256, 512
channels) pair with the five RGB encoder scales. Input: zone mean depth in metres, 0 where invalid.

Submanifold semantics (Graham et al.; spconv's SubMConv2d, SelfToF* Sec. III-D): only valid zones
are active sites. An invalid zone stays exactly zero through every layer, a valid zone's 3x3
convolution gathers only from valid neighbours (missing ones and the grid border count as zero),
and batch normalisation uses statistics of the valid zones only (spconv applies BatchNorm1d to the
active sites' features). On a grid of 8 x 8 zones this is computed exactly and cheaply as a dense
convolution of the zero-filled input followed by multiplying by the validity mask. Where spconv is
installed, `backend="spconv"` runs the same parameters through spconv's SubMConv2d instead.
"""

from __future__ import annotations

import importlib
import itertools
from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import nn

from selftof.errors import UsageError
from selftof.geometry import ShapeError
from selftof.models.resnet import RESNET18_CHANNELS

__all__ = ["MaskedBatchNorm2d", "ToFBackend", "ToFEncoder", "spconv_available"]

ToFBackend = Literal["dense", "spconv"]


def spconv_available() -> bool:
    """Return whether `spconv.pytorch` can be imported."""
    try:
        importlib.import_module("spconv.pytorch")
    except ImportError:
        return False
    return True


class MaskedBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose statistics (and output) cover only the sites where `mask` is True.

    Without a mask it is a plain BatchNorm2d. With one, the valid sites' features are normalised
    exactly as `nn.BatchNorm1d` would normalise them as a list of samples (spconv's BatchNorm over
    active sites), and invalid sites output zero. A training batch with fewer than two valid sites
    cannot give a variance: it is normalised with the running statistics, which it leaves alone.
    """

    def forward_features(self, feats: torch.Tensor) -> torch.Tensor:
        """Normalise a list of site features (N, C) with batch or running statistics."""
        use_batch = self.training or self.running_mean is None
        if use_batch and feats.shape[0] < 2 and self.running_mean is not None:
            use_batch = False
        factor = 0.0
        if use_batch and self.training and self.track_running_stats:
            assert self.num_batches_tracked is not None
            self.num_batches_tracked.add_(1)
            factor = (
                1.0 / float(self.num_batches_tracked)
                if self.momentum is None
                else float(self.momentum)
            )
        return F.batch_norm(
            feats,
            self.running_mean if not use_batch or self.track_running_stats else None,
            self.running_var if not use_batch or self.track_running_stats else None,
            self.weight,
            self.bias,
            use_batch,
            factor,
            self.eps,
        )

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Normalise x (B, C, H, W); with mask (B, 1, H, W) bool, over valid sites only."""
        if mask is None:
            return super().forward(x)
        if not self.training and self.running_mean is not None:
            # Running statistics are per channel, the same for every site: normalising all sites
            # and zeroing the invalid ones equals normalising the list of valid sites, without
            # gathering and scattering them (issue #21: small-op overhead at inference).
            normed = F.batch_norm(
                x, self.running_mean, self.running_var, self.weight, self.bias, False, 0.0, self.eps
            )
            return torch.where(mask, normed, 0.0)
        sites = mask[:, 0]  # (B, H, W)
        channels_last = x.permute(0, 2, 3, 1)
        normed = self.forward_features(channels_last[sites])
        out = torch.zeros_like(channels_last)
        out[sites] = normed.to(out.dtype)
        return out.permute(0, 3, 1, 2)


class _Stage(nn.Module):
    """1x1 conv + BN + ReLU, then padded 3x3 conv (with bias) + ELU."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 1, bias=False)
        self.bn = MaskedBatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=0, bias=True)


class ToFEncoder(nn.Module):
    """Encode zone depths (B, C_in, R, C) into five feature maps at the zone grid.

    `submanifold` selects SelfToF*'s encoder; `backend` = "spconv" runs it through spconv (same
    parameters, same results; needs spconv installed).
    """

    def __init__(
        self,
        in_channels: int = 1,
        channels: tuple[int, ...] = RESNET18_CHANNELS,
        submanifold: bool = False,
        backend: ToFBackend = "dense",
    ) -> None:
        super().__init__()
        if backend == "spconv" and not submanifold:
            raise UsageError("the spconv backend runs the submanifold encoder only")
        if backend == "spconv" and not spconv_available():
            raise UsageError(
                "tof_backend 'spconv' needs spconv installed "
                "(pip install 'selftof[spconv]'; spconv-cu1xx for CUDA)"
            )
        self.in_channels = in_channels
        self.channels = channels
        self.submanifold = submanifold
        self.backend: ToFBackend = backend
        self.stem_conv = nn.Conv2d(in_channels, channels[0], 1, bias=False)
        self.stem_bn = MaskedBatchNorm2d(channels[0])
        self.stages = nn.ModuleList(
            _Stage(c_in, c_out) for c_in, c_out in itertools.pairwise(channels)
        )
        self._spconv_layers: dict[str, Any] = {}

    def forward(
        self, depth_m: torch.Tensor, valid: torch.Tensor | None = None
    ) -> list[torch.Tensor]:
        """Return the five features (B, C_i, R, C) of zone depths (B, C_in, R, C).

        `valid` (B, 1, R, C) bool marks the valid zones; by default a zone is valid where any
        channel is positive. Invalid zones are zeroed on entry in both encoders.
        """
        if depth_m.dim() != 4 or depth_m.shape[1] != self.in_channels:
            raise ShapeError(
                f"ToF input must be (B, {self.in_channels}, R, C), got {tuple(depth_m.shape)}"
            )
        if valid is None:
            valid = (depth_m > 0).any(dim=1, keepdim=True)
        if valid.shape != (depth_m.shape[0], 1, *depth_m.shape[2:]):
            raise ShapeError(
                f"ToF validity must be (B, 1, R, C) like the depth, got {tuple(valid.shape)}"
            )
        valid = valid.bool()
        x = torch.where(valid, depth_m, torch.zeros_like(depth_m))
        if self.backend == "spconv":
            return self._forward_spconv(x, valid)
        if not self.submanifold:
            return self._forward_dense(x)
        return self._forward_masked(x, valid)

    def _forward_dense(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Run SelfToF's dense encoder (reflection padding, plain BN)."""
        x = F.relu(self.stem_bn(self.stem_conv(x)))
        outs = [x]
        for stage in self.stages:
            assert isinstance(stage, _Stage)
            x = F.relu(stage.bn(stage.conv1(x)))
            x = F.elu(stage.conv2(F.pad(x, (1, 1, 1, 1), mode="reflect")))
            outs.append(x)
        return outs

    def _forward_masked(self, x: torch.Tensor, valid: torch.Tensor) -> list[torch.Tensor]:
        """Run the submanifold encoder as masked dense convolutions (exact on any grid)."""
        m = valid.to(x.dtype)
        x = F.relu(self.stem_bn(self.stem_conv(x), valid))
        outs = [x]
        for stage in self.stages:
            assert isinstance(stage, _Stage)
            # A 1x1 conv without bias keeps invalid sites at zero; BN then zeroes them itself.
            x = F.relu(stage.bn(stage.conv1(x), valid))
            # Zero padding (the conv's own, not a separate pad): a site outside the grid is not
            # active, like a missing neighbour.
            conv = F.conv2d(x, stage.conv2.weight, stage.conv2.bias, padding=1)
            x = F.elu(conv * m)
            outs.append(x)
        return outs

    def _spconv_subm(self, in_channels: int, out_channels: int) -> Any:
        """Return a cached spconv SubMConv2d (3x3, no bias) whose weight is replaced per call."""
        key = f"{in_channels}x{out_channels}"
        if key not in self._spconv_layers:
            spconv = importlib.import_module("spconv.pytorch")
            # All layers share one rulebook: the active sites never change in a submanifold net.
            self._spconv_layers[key] = spconv.SubMConv2d(
                in_channels, out_channels, 3, bias=False, indice_key="selftof_subm3"
            )
        return self._spconv_layers[key]

    def _forward_spconv(self, x: torch.Tensor, valid: torch.Tensor) -> list[torch.Tensor]:
        """Run the submanifold encoder through spconv with this module's own parameters."""
        if (
            torch.is_grad_enabled()
            and not x.is_cuda
            and any(p.requires_grad for p in self.parameters())
        ):
            # spconv 2.x's CPU build runs forward only; its backward asks for a CUDA stream.
            raise UsageError(
                "tof_backend 'spconv' has no backward pass on CPU: train with tof_backend "
                "'dense' (the same results), or run spconv under torch.no_grad()"
            )
        spconv = importlib.import_module("spconv.pytorch")
        hwio = bool(getattr(importlib.import_module("spconv.pytorch.conv"), "FILTER_HWIO", False))
        batch, _, rows, cols = x.shape
        idx = valid[:, 0].nonzero()  # (N, 3): batch, row, col
        feats = x.permute(0, 2, 3, 1)[idx[:, 0], idx[:, 1], idx[:, 2]]
        # spconv reads the index buffer as row-major memory, whatever its strides; nonzero() may
        # return a column-major (N, 3) view, which spconv would read as scrambled sites.
        indices = idx.to(torch.int32).contiguous()
        tensor = spconv.SparseConvTensor(feats.contiguous(), indices, [rows, cols], batch)

        def to_dense(f: torch.Tensor) -> torch.Tensor:
            out = f.new_zeros(batch, rows, cols, f.shape[1])
            out[idx[:, 0], idx[:, 1], idx[:, 2]] = f
            return out.permute(0, 3, 1, 2)

        # A 1x1 submanifold conv is a per-site linear map; apply it to the feature list directly.
        f = F.relu(self.stem_bn.forward_features(F.linear(feats, self.stem_conv.weight.flatten(1))))
        outs = [to_dense(f)]
        for stage in self.stages:
            assert isinstance(stage, _Stage)
            f = F.relu(stage.bn.forward_features(F.linear(f, stage.conv1.weight.flatten(1))))
            conv = self._spconv_subm(stage.conv2.in_channels, stage.conv2.out_channels)
            conv.train(self.training)
            weight = _spconv_weight(stage.conv2.weight, tuple(conv.weight.shape), hwio)
            result = torch.func.functional_call(
                conv, {"weight": weight}, (tensor.replace_feature(f),)
            )
            tensor = result
            assert stage.conv2.bias is not None
            f = F.elu(result.features + stage.conv2.bias)
            outs.append(to_dense(f))
        return outs


def _spconv_weight(weight: torch.Tensor, target: tuple[int, ...], hwio: bool) -> torch.Tensor:
    """Permute a torch conv weight (out, in, kh, kw) into the layout an spconv layer stores."""
    out_c, in_c, kh, kw = weight.shape
    if target == (out_c, kh, kw, in_c):  # KRSC, spconv 2.x's default
        return weight.permute(0, 2, 3, 1).contiguous()
    if hwio and target == (kh, kw, in_c, out_c):  # RSCK
        return weight.permute(2, 3, 1, 0).contiguous()
    if target == (kh, kw, out_c, in_c):  # RSKC (native algorithm on older builds)
        return weight.permute(2, 3, 0, 1).contiguous()
    raise ShapeError(f"unknown spconv weight layout {target} for a {tuple(weight.shape)} kernel")
