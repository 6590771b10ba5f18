"""The in-project ResNet18: torchvision's names, feature channels, weight loading."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from selftof.errors import CheckpointError
from selftof.models import ResNetEncoder, build_depth_net, load_pretrained, load_resnet18_weights
from selftof.models.config import model_preset

# A sample of torchvision resnet18's state-dict keys (torchvision/models/resnet.py naming).
TORCHVISION_KEYS = (
    "conv1.weight",
    "bn1.weight",
    "bn1.running_var",
    "bn1.num_batches_tracked",
    "layer1.0.conv1.weight",
    "layer1.1.bn2.bias",
    "layer2.0.downsample.0.weight",
    "layer2.0.downsample.1.running_mean",
    "layer3.1.conv2.weight",
    "layer4.0.downsample.1.weight",
    "layer4.1.bn2.running_var",
)
TORCHVISION_N_KEYS = 122  # 120 encoder entries + fc.weight + fc.bias


def _imagenet_like_state(seed: int = 0) -> dict[str, torch.Tensor]:
    """Return a torchvision-keyed ResNet18 state dict with random values and a classifier."""
    gen = torch.Generator().manual_seed(seed)
    state = {
        k: (torch.randn(v.shape, generator=gen) if v.is_floating_point() else v.clone())
        for k, v in ResNetEncoder().state_dict().items()
    }
    for k in state:
        if k.endswith("running_var"):
            state[k] = state[k].abs() + 0.5
    state["fc.weight"] = torch.randn(1000, 512, generator=gen)
    state["fc.bias"] = torch.randn(1000, generator=gen)
    return state


def test_keys_and_channels_are_torchvision_resnet18s() -> None:
    encoder = ResNetEncoder()
    keys = set(encoder.state_dict())
    assert set(TORCHVISION_KEYS) <= keys
    assert len(keys) + 2 == TORCHVISION_N_KEYS
    features = encoder(torch.rand(2, 3, 64, 96))
    assert [f.shape[1] for f in features] == [64, 64, 128, 256, 512]
    assert [tuple(f.shape[-2:]) for f in features] == [(32, 48), (16, 24), (8, 12), (4, 6), (2, 3)]


def test_weights_file_loads_unchanged(tmp_path: Path) -> None:
    state = _imagenet_like_state()
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    encoder = ResNetEncoder()
    load_resnet18_weights(encoder, str(path))
    for key, value in encoder.state_dict().items():
        torch.testing.assert_close(value, state[key])


def test_pose_encoder_repeats_and_scales_conv1(tmp_path: Path) -> None:
    path = tmp_path / "resnet18.pth"
    torch.save(_imagenet_like_state(), path)
    single, double = ResNetEncoder(1), ResNetEncoder(2)
    load_resnet18_weights(single, str(path))
    load_resnet18_weights(double, str(path))
    assert double.conv1.weight.shape == (64, 6, 7, 7)
    single.eval()
    double.eval()
    image = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        # The stem: random weights blow deeper activations up past any useful tolerance.
        expected = single(image)[0]
        got = double(torch.cat([image, image], dim=1))[0]
    torch.testing.assert_close(got, expected, atol=1e-4, rtol=1e-4)


def test_load_pretrained_reaches_the_depth_net_encoder(tmp_path: Path) -> None:
    state = _imagenet_like_state(seed=5)
    path = tmp_path / "w.pth"
    torch.save(state, path)
    net = build_depth_net(model_preset("monodepth2"))
    load_pretrained(net, str(path))
    torch.testing.assert_close(net.encoder.layer4[1].bn2.weight, state["layer4.1.bn2.weight"])


def test_bad_weights_give_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    encoder = ResNetEncoder()
    with pytest.raises(CheckpointError, match="does not exist"):
        load_resnet18_weights(encoder, str(tmp_path / "absent.pth"))
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_resnet18_weights(encoder, str(garbage))
    partial = _imagenet_like_state()
    del partial["layer3.0.conv1.weight"]
    torch.save(partial, tmp_path / "partial.pth")
    with pytest.raises(CheckpointError, match=r"missing layer3\.0\.conv1\.weight"):
        load_resnet18_weights(encoder, str(tmp_path / "partial.pth"))
    wrong = _imagenet_like_state()
    wrong["layer1.0.conv1.weight"] = torch.zeros(64, 64, 1, 1)
    torch.save(wrong, tmp_path / "wrong.pth")
    with pytest.raises(CheckpointError, match="shape"):
        load_resnet18_weights(encoder, str(tmp_path / "wrong.pth"))
    # Nothing listens on port 9 of the loopback: the download fails at once, as offline.
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "hub"))
    with pytest.raises(CheckpointError, match="cannot download"):
        load_resnet18_weights(encoder, "http://127.0.0.1:9/resnet18-f37072fd.pth")
