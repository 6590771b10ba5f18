"""The third candidate of a start_or_last fine-tune: the blend of its starting and last weights
(`keep_blend`, `BestKeeper.measure_blend`, `blend_states`)."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from torch import nn

from selftof.errors import UsageError
from selftof.train import selection
from selftof.train.config import TrainConfig
from selftof.train.selection import BestKeeper, blend_states
from selftof_cli.commands.train import _echo_selection


def _start_or_last(net: nn.Module, **rule: Any) -> BestKeeper:
    """A start_or_last keeper of `net` with the 1 % bar, the hold-out not deciding."""
    loader: Any = []
    return BestKeeper(
        net, loader, lambda b: b, 0, None, keep=True, rule="start_or_last",  # type: ignore[arg-type]
        min_photometric_gain=0.01, require_holdout=False, **rule,
    )  # fmt: skip


def _keeper(
    monkeypatch: pytest.MonkeyPatch,
    photometrics: list[list[float]],
    blend: list[float] | None,
    sigmas: float = 2.0,
) -> tuple[BestKeeper, nn.Module, list[torch.Tensor]]:
    """A start_or_last keeper (1 % bar, `sigmas` standard errors, masked) measured once per
    entry of `photometrics` (each validation triplet's loss; the weights change between
    readings, the first at step 0), then, when `blend` is given, the blend's reading. Returns
    the keeper, its module and the weights at each reading."""
    readings = iter([*photometrics, *([blend] if blend is not None else [])])
    monkeypatch.setattr(
        selection, "holdout_signal", lambda *_, **__: {"abs_rel": 0.05, "mae_m": 0.1}
    )
    monkeypatch.setattr(selection, "photometric_triplets", lambda *_, **__: next(readings))
    net = nn.Sequential(nn.Linear(2, 1), nn.BatchNorm1d(1))
    keeper = _start_or_last(net, masked_photometric=True, photometric_sigmas=sigmas)
    seen = []
    for step in range(len(photometrics)):
        with torch.no_grad():
            net[0].weight.fill_(float(step))
            net[1].running_mean.fill_(float(10 * step))
        net[1].num_batches_tracked.fill_(step)
        seen.append(net[0].weight.detach().clone())
        keeper.measure(step * 100)
    if blend is not None:
        keeper.measure_blend(0.5)
    return keeper, net, seen


START = [0.050, 0.051, 0.049, 0.050]
"""A start's four validation triplets (mean 0.050)."""


def _fell(share: float, spread: float = 0.0) -> list[float]:
    """The start's triplets, each lower by `share` of their mean, give or take `spread`."""
    return [v - share * 0.050 + (spread if i % 2 else -spread) for i, v in enumerate(START)]


def test_blend_states_mixes_the_floating_weights_and_keeps_the_last_counts() -> None:
    start = {"w": torch.tensor([0.0, 2.0]), "n": torch.tensor(3)}
    last = {"w": torch.tensor([4.0, 6.0]), "n": torch.tensor(7)}
    mixed = blend_states(start, last, 0.25)
    assert torch.allclose(mixed["w"], torch.tensor([1.0, 3.0]))
    assert mixed["n"].item() == 7
    assert last["w"].tolist() == [4.0, 6.0]  # the inputs are left as they were
    for share in (0.0, 1.0, -0.5, float("nan")):
        with pytest.raises(ValueError, match="blend share"):
            blend_states(start, last, share)
    with pytest.raises(ValueError, match="same network"):
        blend_states({"w": start["w"]}, last, 0.5)


@pytest.mark.parametrize(
    ("last", "blend", "kept"),
    [
        (_fell(0.05), _fell(0.03), "last"),  # both confirmed, the last lower: the last
        (_fell(0.03), _fell(0.05), "blend"),  # both confirmed, the blend lower: the blend
        (_fell(0.04, 0.004), _fell(0.03), "blend"),  # the last's triplets disagree: the blend
        (_fell(-0.02), _fell(0.02), "blend"),  # the last rose, the blend fell: the blend
        (_fell(0.005), _fell(0.004), "start"),  # neither by 1 %: the start
        (_fell(0.02), _fell(-0.01), "last"),  # the blend rose: the last
    ],
)
def test_the_confirmed_candidate_with_the_lower_loss_is_kept(
    monkeypatch: pytest.MonkeyPatch, last: list[float], blend: list[float], kept: str
) -> None:
    keeper, net, seen = _keeper(monkeypatch, [START, _fell(0.01), last], blend)
    assert keeper.kept_weights() == kept
    state = keeper.best_state()
    assert state is not None
    want = {"start": seen[0], "last": seen[2], "blend": (seen[0] + seen[2]) / 2}[kept]
    assert torch.allclose(state["0.weight"], want)
    if kept == "blend":  # BatchNorm's statistics are blended too, its count is the last's
        assert state["1.running_mean"].item() == pytest.approx(10.0)
        assert state["1.num_batches_tracked"].item() == 2
    assert net[0].weight.equal(seen[2])  # the module keeps the last weights
    report = keeper.report()
    assert report is not None and report["kept_weights"] == kept and report["blend_share"] == 0.5
    assert report["blend"]["step"] == 200 and report["blend_photometric_fall"] == pytest.approx(
        1 - sum(blend) / sum(START)
    )


def test_no_blend_without_a_step_or_a_start_at_step_zero(monkeypatch: pytest.MonkeyPatch) -> None:
    keeper, _, _ = _keeper(monkeypatch, [START], None)
    assert keeper.measure_blend(0.5) is None  # nothing trained: nothing to blend
    assert keeper.kept_weights() == "start" and "blend" not in (keeper.report() or {})

    readings = iter([START, _fell(0.05)])
    monkeypatch.setattr(selection, "photometric_triplets", lambda *_, **__: next(readings))
    resumed = _start_or_last(nn.Linear(2, 1))
    resumed.measure(150)  # a resumed run: its first measurement is not its start
    resumed.measure(300)
    assert resumed.measure_blend(0.5) is None and resumed.kept_weights() == "last"


def test_the_command_says_it_kept_the_blend_and_why(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    keeper, _, _ = _keeper(monkeypatch, [START, _fell(0.01), _fell(0.04, 0.004)], _fell(0.03))
    _echo_selection(keeper.report())  # type: ignore[arg-type]
    out = capsys.readouterr().out
    assert "blend (50% of the last weights): zone hold-out abs_rel 0.0500" in out
    assert (
        "kept the blend of the starting and last weights (50% of the last: the masked "
        "validation photometric loss fell by 3.0% ± 0.0%, at least the 1% and 2 standard "
        "errors that confirm a change, where the last weights' fell by 4.0% ± 4.6%)" in out
    )

    keeper, _, _ = _keeper(monkeypatch, [START, _fell(0.01), _fell(0.05)], _fell(0.03))
    _echo_selection(keeper.report())  # type: ignore[arg-type]
    out = capsys.readouterr().out
    assert "kept the last weights (" in out and "; the blend's fell by 3.0% ± 0.0%, step 200" in out


@pytest.mark.parametrize("share", [-0.1, 1.0, float("nan")])
def test_a_blend_share_outside_zero_to_one_is_refused(share: float) -> None:
    with pytest.raises(UsageError, match="keep_blend"):
        TrainConfig(keep_blend=share)
