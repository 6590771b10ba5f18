"""`selftof evaluate`: the table, the files, a log input, one-line refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from unit.inference.evalkit import tiny_model

from selftof_cli.main import cli


@pytest.fixture(scope="module")
def model_run(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path) -> Path:
    return tiny_model(tmp_path_factory, tiny_dataset)


def test_evaluate_a_dataset_with_a_model(
    tiny_dataset: Path, model_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "eval"
    args = ["evaluate", str(tiny_dataset), "--model", str(model_run), "-o", str(out)]
    more = ["--drop-rate", "0,0.4", "--figure-frames", "2", "--max-frames", "4"]
    result = CliRunner().invoke(cli, [*args, *more])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert any("lower is better" in line for line in lines)
    pose_head = next(i for i, line in enumerate(lines) if line.startswith("relative pose"))
    holdout_head = next(i for i, line in enumerate(lines) if line.startswith("zone hold-out"))
    assert holdout_head < pose_head
    holdout = [line.split()[0] for line in lines[holdout_head + 2 : pose_head] if line.strip()]
    assert holdout == ["selftof", "nearest", "bilinear", "guided"]
    depth_lines = lines[:holdout_head]
    rows = [line.split() for line in depth_lines if line.split()[:1] in (["selftof"], ["guided"])]
    assert [r[:4] for r in rows[:2]] == [
        ["selftof", "Yes", "0.0", "all"],
        ["guided", "Yes", "0.0", "all"],
    ]
    assert len(rows) == 2 * 5  # both methods at SR 0 (all, in) and SR 0.4 (all, in, out of zone)
    assert "wrote" in lines[-1] and "5 figures" in lines[-1] and "pose.csv" in lines[-1]
    # The run's PoseNet against the simulator's ground-truth poses, at both drop rates.
    assert lines[pose_head + 1].split()[:3] == ["method", "SR", "pairs"]
    assert [line.split()[1] for line in lines[pose_head + 3 : pose_head + 5]] == ["0.0", "0.4"]
    data = json.loads((out / "metrics.json").read_text())
    assert data["settings"]["methods"] == ["selftof", "nearest", "bilinear", "guided"]
    assert (out / "metrics.csv").is_file() and (out / "figures" / "error_vs_depth.png").is_file()
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "--force" in again.output


def test_evaluate_a_log_with_the_ingest_options(tiny_dataset: Path, tmp_path: Path) -> None:
    log = tmp_path / "session.mcap"
    shutil.copy(tiny_dataset.parent / "session.mcap", log)
    args = ["evaluate", str(log), "--size", "64", "--methods", "nearest,guided"]
    result = CliRunner().invoke(cli, [*args, "--guided-radius", "3", "--figure-frames", "0"])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "session.mcap.eval" / "metrics.json").read_text())
    assert data["input"]["kind"] == "log"
    assert data["dataset"]["image_size"] == {"height": 64, "width": 64}
    assert data["settings"]["baselines"]["guided_radius_px"] == 3
    assert [r["method"] for r in data["results"]] == ["nearest", "guided"] * 2  # all, in zone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["session.mcap", "session.mcap.eval"]


@pytest.mark.parametrize(
    ("extra", "text"),
    [
        (["--methods", "selftof"], "needs a trained model"),
        (["--methods", "nearest,cubic"], "unknown method 'cubic'"),
        (["--drop-rate", "0,abc"], "--drop-rate takes"),
        (["--drop-rate", "1.5"], "drop rates must be in [0, 1)"),
        (["--size", "128"], "--size: only for a log"),
        # Given is given, also at the default value (click's parameter source, not the value).
        (["--valid-status", "5,9", "--layout", "fov"], "--layout, --valid-status: only for a log"),
        (["--min-depth", "5", "--max-depth", "1"], "--min-depth"),
        (["--guided-radius", "0"], "--guided-radius must be auto or >= 1"),
        (["--guided-radius", "2.5"], "whole pixels"),
        (["--guided-eps", "-1"], "--guided-eps > 0"),
        (["--guided-eps", "nan"], "--guided-eps takes finite numbers"),
        (["--guided-radius", "auto", "--guided-eps", "1,0.1"], "cannot be swept"),
        (["--flip-average"], "is for a model (--model)"),
    ],
)
def test_refusals_are_one_line_usage_errors(
    tiny_dataset: Path, tmp_path: Path, extra: list[str], text: str
) -> None:
    out = tmp_path / "eval"
    result = CliRunner().invoke(cli, ["evaluate", str(tiny_dataset), "-o", str(out), *extra])
    assert result.exit_code == 2, result.output
    (line,) = result.output.strip().splitlines()
    assert line.startswith("error: ") and text in line
    assert not out.exists()


def test_evaluate_the_bundled_default_model(
    tiny_dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from unit.models.defaultkit import bundle_tiny_default, use_default_dir

    bundle_tiny_default(tmp_path / "default", size=64)
    use_default_dir(monkeypatch, tmp_path / "default")
    out = tmp_path / "eval"
    args = ["evaluate", str(tiny_dataset), "--model", "default", "-o", str(out)]
    result = CliRunner().invoke(cli, [*args, "--max-frames", "2", "--figure-frames", "0"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert any(row["method"] == "selftof" for row in metrics["results"])


def test_flip_averaging_is_the_models_unless_told(
    tiny_dataset: Path, model_run: Path, tmp_path: Path
) -> None:
    scores = {}
    for flag in ([], ["--flip-average"], ["--no-flip-average"]):
        out = tmp_path / f"eval{len(scores)}"
        args = ["evaluate", str(tiny_dataset), "--model", str(model_run), "-o", str(out)]
        more = ["--methods", "selftof", "--max-frames", "3", "--figure-frames", "0"]
        result = CliRunner().invoke(cli, [*args, *more, "--holdout-frames", "0", *flag])
        assert result.exit_code == 0, result.output
        data = json.loads((out / "metrics.json").read_text())
        (row,) = [r for r in data["results"] if r["region"] == "all"]
        scores[" ".join(flag)] = (data["model"]["flip_average"], row["abs_rel"])
    # The tiny run's config does not flip; told to, the same weights give another depth.
    assert scores[""] == scores["--no-flip-average"] and scores[""][0] is False
    assert scores["--flip-average"][0] is True
    assert scores["--flip-average"][1] != pytest.approx(scores[""][1], rel=1e-6)


def test_evaluate_names_a_missing_model(tiny_dataset: Path, tmp_path: Path) -> None:
    missing = tmp_path / "no-such-run"
    result = CliRunner().invoke(cli, ["evaluate", str(tiny_dataset), "--model", str(missing)])
    assert result.exit_code == 2  # a path named on the command line that is not there
    assert "does not exist" in result.output and str(missing) in result.output


def test_a_guided_filter_sweep_and_the_best_classic_line(
    tiny_dataset: Path, model_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "eval"
    args = ["evaluate", str(tiny_dataset), "--model", str(model_run), "-o", str(out)]
    sweep = ["--guided-radius", "2,3", "--guided-eps", "1,0.0001", "--drop-rate", "0,0.4"]
    result = CliRunner().invoke(cli, [*args, *sweep, "--max-frames", "3", "--figure-frames", "0"])
    assert result.exit_code == 0, result.output
    data = json.loads((out / "metrics.json").read_text())
    guided = sorted({r["method"] for r in data["results"] if r["method"].startswith("guided")})
    assert guided == [
        "guided@r2,eps0.0001",
        "guided@r2,eps1",
        "guided@r3,eps0.0001",
        "guided@r3,eps1",
    ]
    best = {(b["drop_rate"], b["region"]): b for b in data["best_classic"]}
    assert set(best) == {
        (0.0, "all"),
        (0.0, "in_zone"),
        (0.4, "all"),
        (0.4, "in_zone"),
        (0.4, "out_of_zone"),
    }
    # The best classic row is the lowest classic abs_rel, and the model's ratio is against it.
    classic = [
        r
        for r in data["results"]
        if (r["drop_rate"], r["region"]) == (0.0, "all") and r["method"] != "selftof"
    ]
    lowest = min(classic, key=lambda r: r["abs_rel"])
    model = next(
        r
        for r in data["results"]
        if (r["drop_rate"], r["region"], r["method"]) == (0.0, "all", "selftof")
    )
    assert best[(0.0, "all")]["method"] == lowest["method"]
    assert best[(0.0, "all")]["ratios"]["selftof"] == pytest.approx(
        model["abs_rel"] / lowest["abs_rel"]
    )
    assert f"best classic at SR 0.0, all: {lowest['method']}" in result.output
