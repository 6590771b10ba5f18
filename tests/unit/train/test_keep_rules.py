"""Which weights a fine-tune keeps: the best of every measurement, or the last unless the zone
hold-out says it is worse than the start (`keep_best=start_or_last`)."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from torch import nn

from selftof.train import selection
from selftof.train.selection import BestKeeper
from selftof_cli.commands.train import _echo_selection


def _scripted_keeper(
    monkeypatch: pytest.MonkeyPatch, holdouts: list[float], rule: selection.KeepRule
) -> tuple[BestKeeper, list[torch.Tensor]]:
    """A keeper whose hold-out reads `holdouts` in turn; the weights change between readings.
    Returns it after all readings, and the module's weights at each reading."""
    values = iter(holdouts)

    def holdout(*_: Any, **__: Any) -> dict[str, float]:
        return {"abs_rel": next(values), "mae_m": 0.1}

    monkeypatch.setattr(selection, "holdout_signal", holdout)
    monkeypatch.setattr(selection, "photometric_signal", lambda *_, **__: 0.05)
    net = nn.Linear(2, 1)
    keeper = BestKeeper(net, [], lambda b: b, 0, None, keep=True, rule=rule)  # type: ignore[arg-type]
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
