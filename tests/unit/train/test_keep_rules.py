"""Which weights a fine-tune keeps: the best of every measurement, or the last unless the zone
hold-out says it is worse than the start or the validation photometric loss does not confirm
the change (`keep_best=start_or_last`)."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from torch import nn

from selftof.train import selection
from selftof.train.selection import BestKeeper
from selftof_cli.commands.train import _echo_selection


def _scripted_keeper(
    monkeypatch: pytest.MonkeyPatch,
    holdouts: list[float],
    rule: selection.KeepRule,
    photometrics: list[float | list[float] | None] | None = None,
    min_photometric_gain: float = 0.0,
    masked_photometric: bool = False,
    require_holdout: bool = True,
    photometric_sigmas: float = 0.0,
) -> tuple[BestKeeper, list[torch.Tensor]]:
    """A keeper whose hold-out reads `holdouts` in turn (and its photometric loss
    `photometrics`, else 0.05 each time); the weights change between readings. Returns it after
    all readings, and the module's weights at each reading."""
    values = iter(holdouts)
    photos = iter(photometrics or [0.05] * len(holdouts))

    def holdout(*_: Any, **__: Any) -> dict[str, float]:
        return {"abs_rel": next(values), "mae_m": 0.1}

    monkeypatch.setattr(selection, "holdout_signal", holdout)

    def triplets(*_: Any, **__: Any) -> list[float] | None:
        value = next(photos)
        return value if value is None or isinstance(value, list) else [value] * 4

    monkeypatch.setattr(selection, "photometric_triplets", triplets)
    net = nn.Linear(2, 1)
    keeper = BestKeeper(
        net,  # type: ignore[arg-type]
        [],  # type: ignore[arg-type]
        lambda b: b,
        0,
        None,
        keep=True,
        rule=rule,
        min_photometric_gain=min_photometric_gain,
        masked_photometric=masked_photometric,
        require_holdout=require_holdout,
        photometric_sigmas=photometric_sigmas,
    )
    seen = []
    for step in range(len(holdouts)):
        with torch.no_grad():
            net.weight.fill_(float(step))
        seen.append(net.weight.detach().clone())
        keeper.measure(step * 10)
    return keeper, seen


def test_best_keeps_the_minimum_of_every_measurement(monkeypatch: pytest.MonkeyPatch) -> None:
    keeper, seen = _scripted_keeper(monkeypatch, [0.10, 0.08, 0.09], "best")
    assert keeper.best is not None and keeper.best.step == 10
    assert keeper.best_state()["weight"].equal(seen[1])  # type: ignore[index]


@pytest.mark.parametrize(
    ("holdouts", "kept"),
    [
        ([0.10, 0.08, 0.09], 2),  # the end is better than the start: the last weights
        ([0.10, 0.08, 0.10], 2),  # as good as the start: still the last
        ([0.10, 0.08, 0.12], 0),  # worse than the start: the starting weights
        ([0.10], 0),  # nothing trained
    ],
)
def test_start_or_last_compares_only_the_two_ends(
    monkeypatch: pytest.MonkeyPatch, holdouts: list[float], kept: int
) -> None:
    keeper, seen = _scripted_keeper(monkeypatch, holdouts, "start_or_last")
    assert keeper.best is not None and keeper.best.step == 10 * kept
    assert keeper.best_state()["weight"].equal(seen[kept])  # type: ignore[index]
    report = keeper.report()
    assert report is not None and report["rule"] == "start_or_last"
    assert report["best"]["step"] == 10 * kept and report["kept"]


@pytest.mark.parametrize(
    ("holdouts", "photometrics", "kept"),
    [
        ([0.10, 0.08, 0.09], [0.050, 0.049, 0.0480], 2),  # hold-out better, photometric -4 %
        ([0.10, 0.08, 0.09], [0.050, 0.049, 0.0490], 0),  # -2 %, under the bar (3 %): the start
        ([0.10, 0.08, 0.09], [0.050, 0.040, 0.0499], 0),  # a better middle does not count
        ([0.10, 0.08, 0.09], [0.050, 0.049, 0.0520], 0),  # the photometric rose: the start
        ([0.10, 0.08, 0.12], [0.050, 0.049, 0.0400], 0),  # hold-out worse: the start all the same
        ([0.10, 0.08, 0.09], [None, None, None], 2),  # no photometric (supervised): hold-out
    ],
)
def test_start_or_last_needs_the_photometric_loss_to_confirm_the_change(
    monkeypatch: pytest.MonkeyPatch,
    holdouts: list[float],
    photometrics: list[float | None],
    kept: int,
) -> None:
    keeper, seen = _scripted_keeper(
        monkeypatch, holdouts, "start_or_last", photometrics, min_photometric_gain=0.03
    )
    assert keeper.best is not None and keeper.best.step == 10 * kept
    assert keeper.best_state()["weight"].equal(seen[kept])  # type: ignore[index]


@pytest.mark.parametrize(("final", "kept"), [(0.0485, 2), (0.0490, 2), (0.04951, 0)])
def test_the_photometric_bar_is_a_share_of_the_start(
    monkeypatch: pytest.MonkeyPatch, final: float, kept: int
) -> None:
    keeper, seen = _scripted_keeper(
        monkeypatch, [0.10, 0.08, 0.09], "start_or_last", [0.050, 0.049, final], 0.01
    )
    assert keeper.best is not None and keeper.best.step == 10 * kept
    assert keeper.best_state()["weight"].equal(seen[kept])  # type: ignore[index]


def test_a_photometric_bar_outside_zero_to_one_is_refused() -> None:
    for bar in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="min_photometric_gain"):
            BestKeeper(
                nn.Linear(1, 1),  # type: ignore[arg-type]
                [],  # type: ignore[arg-type]
                lambda b: b,
                0,
                None,
                keep=True,
                rule="start_or_last",
                min_photometric_gain=bar,
            )


@pytest.mark.parametrize(
    ("final", "said"),
    [
        (
            0.04995,
            [
                "kept the starting weights (the validation photometric loss fell by 0.1%",
                "less than the 1% that confirms a change",
            ],
        ),
        (0.0502, ["the validation photometric loss did not fall, where a fall of 1% confirms"]),
        (
            0.045,
            [
                "kept the last weights (the zone hold-out at the end is not worse",
                "the validation photometric loss fell by 10.0%",
            ],
        ),
    ],
)
def test_the_command_says_whether_the_images_confirmed_the_change(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    final: float,
    said: list[str],
) -> None:
    keeper, _ = _scripted_keeper(
        monkeypatch, [0.10, 0.08, 0.09], "start_or_last", [0.050, 0.049, final], 0.01
    )
    _echo_selection(keeper.report())  # type: ignore[arg-type]
    out = capsys.readouterr().out
    for text in said:
        assert text in out


def test_the_command_names_the_masked_photometric_loss(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    keeper, _ = _scripted_keeper(
        monkeypatch, [0.10, 0.09], "start_or_last", [0.050, 0.0499], 0.01, masked_photometric=True
    )
    report = keeper.report()
    assert report is not None and report["photometric"] == "masked"
    _echo_selection(report)
    out = capsys.readouterr().out
    assert "the masked validation photometric loss fell by 0.2%, less than the 1%" in out
    assert "val photometric (masked) 0.0500" in out


@pytest.mark.parametrize(("final", "kept"), [(0.0490, 1), (0.0498, 0)])
def test_without_the_hold_out_the_photometric_loss_decides_alone(
    monkeypatch: pytest.MonkeyPatch, final: float, kept: int
) -> None:
    # The hold-out got worse (0.10 -> 0.12) either way.
    keeper, seen = _scripted_keeper(
        monkeypatch, [0.10, 0.12], "start_or_last", [0.050, final], 0.01, require_holdout=False
    )
    assert keeper.best is not None and keeper.best.step == 10 * kept
    assert keeper.best_state()["weight"].equal(seen[kept])  # type: ignore[index]
    report = keeper.report()
    assert report is not None and report["require_holdout"] is False


def test_the_command_says_the_images_alone_confirmed_the_last_weights(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    keeper, _ = _scripted_keeper(
        monkeypatch,
        [0.10, 0.12],
        "start_or_last",
        [0.050, 0.045],
        0.01,
        masked_photometric=True,
        require_holdout=False,
    )
    _echo_selection(keeper.report())  # type: ignore[arg-type]
    captured = capsys.readouterr()
    assert (
        "kept the last weights (the masked validation photometric loss fell by 10.0% ± 0.0% (one "
        "standard error over 4 validation triplets), at least the 1% that confirms a change)"
        in captured.out
    )
    assert "hold-out worse (0.1000 -> 0.1200); model.pt holds the last weights" in captured.err


AGREED = [0.050, 0.040, 0.060, 0.050]
"""Per validation triplet at the start (mean 0.05)."""


@pytest.mark.parametrize(
    ("final", "kept"),
    [
        ([0.049, 0.039, 0.059, 0.049], 1),  # every triplet 2 % lower: the fall is sure
        ([0.030, 0.060, 0.040, 0.066], 0),  # 2 % lower on the mean, the triplets disagree
        ([0.049], 0),  # other triplets: no standard error, nothing confirmed
    ],
)
def test_the_photometric_fall_must_stand_out_of_its_standard_error(
    monkeypatch: pytest.MonkeyPatch, final: list[float], kept: int
) -> None:
    keeper, seen = _scripted_keeper(
        monkeypatch,
        [0.10, 0.12],
        "start_or_last",
        [AGREED, final],
        0.01,
        require_holdout=False,
        photometric_sigmas=2.0,
    )
    assert keeper.best is not None and keeper.best.step == 10 * kept
    assert keeper.best_state()["weight"].equal(seen[kept])  # type: ignore[index]


def test_the_photometric_fall_and_its_standard_error() -> None:
    start = selection.SignalPoint(0, None, None, 0.05, tuple(AGREED))
    end = selection.SignalPoint(10, None, None, 0.049, (0.049, 0.039, 0.059, 0.049))
    fall, se = selection.photometric_fall(start, end)
    assert fall == pytest.approx(0.02) and se == pytest.approx(0.0, abs=1e-12)
    noisy = selection.SignalPoint(10, None, None, 0.049, (0.030, 0.060, 0.040, 0.066))
    fall, se = selection.photometric_fall(start, noisy)
    per_triplet = torch.tensor([0.020, -0.020, 0.020, -0.016]) / 0.05
    assert fall == pytest.approx(0.02)
    assert se == pytest.approx(float(per_triplet.std() / 2), rel=1e-6)
    _, unknown = selection.photometric_fall(start, selection.SignalPoint(10, None, None, 0.049))
    assert unknown == float("inf")


def test_the_command_says_when_the_triplets_do_not_agree_on_the_fall(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    keeper, _ = _scripted_keeper(
        monkeypatch,
        [0.10, 0.09],
        "start_or_last",
        [AGREED, [0.030, 0.060, 0.040, 0.066]],
        0.01,
        masked_photometric=True,
        require_holdout=False,
        photometric_sigmas=2.0,
    )
    _echo_selection(keeper.report())  # type: ignore[arg-type]
    out = capsys.readouterr().out
    assert (
        "kept the starting weights (the masked validation photometric loss fell by 2.0% ± " in out
    )
    assert "(one standard error over 4 validation triplets), less than the 2 standard errors" in out
    assert "the triplets do not agree on it" in out


def test_the_command_says_which_end_it_kept(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for holdouts, said in [
        ([0.10, 0.08, 0.09], "kept the last weights (the zone hold-out at the end is not worse"),
        ([0.10, 0.08, 0.12], "kept the starting weights (the zone hold-out at the end is worse"),
        ([0.10], "kept the starting weights (no step trained)"),
    ]:
        keeper, _ = _scripted_keeper(monkeypatch, holdouts, "start_or_last")
        _echo_selection(keeper.report())  # type: ignore[arg-type]
        out = capsys.readouterr()
        assert said in out.out
        assert ("hold-out worse" in out.err) == (holdouts[-1] > holdouts[0])


def test_an_unknown_rule_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown keep rule"):
        BestKeeper(nn.Linear(1, 1), [], lambda b: b, 0, None, keep=True, rule="median")  # type: ignore[arg-type]


def test_a_rise_of_the_photometric_loss_is_stated_as_a_share(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # A rise under the 4 digits of the signals' lines: the warning says how much.
    keeper, _ = _scripted_keeper(
        monkeypatch,
        [0.10, 0.09],
        "start_or_last",
        [0.01461, 0.01462],
        0.01,
        masked_photometric=True,
    )
    _echo_selection(keeper.report())  # type: ignore[arg-type]
    err = capsys.readouterr().err
    assert "the masked validation photometric loss rose by 0.1% (0.01461 -> 0.01462)" in err
