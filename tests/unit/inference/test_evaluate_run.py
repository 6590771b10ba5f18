"""`run_evaluation`: the results folder, reproducibility, logs, a trained model, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from unit.inference.evalkit import Oracle, eval_dataset, ingest_config, tiny_model

from selftof.data.frames import GroundTruthFrames
from selftof.errors import InputError, UsageError
from selftof.inference.estimate import ModelEstimator
from selftof.inference.evaluate import EvaluateConfig, evaluate_frames
from selftof.inference.evaluate_run import default_output, run_evaluation
from selftof.models.config import model_preset
from selftof.models.depth_net import build_depth_net
from selftof.models.loading import LoadedModel


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return eval_dataset(tmp_path_factory)


@pytest.fixture(scope="module")
def model_run(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path) -> Path:
    return tiny_model(tmp_path_factory, tiny_dataset)


def test_writes_the_results_folder(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    cfg = EvaluateConfig(drop_rates=(0.0, 0.4), figure_frames=2)
    summary = run_evaluation(dataset, cfg, out_dir=out)
    assert summary.out_dir == out
    names = sorted(str(f.relative_to(out)) for f in summary.files)
    assert names == [
        "figures/error_maps_00000_sr0.0.png",
        "figures/error_maps_00000_sr0.4.png",
        "figures/error_maps_00019_sr0.0.png",
        "figures/error_maps_00019_sr0.4.png",
        "figures/error_vs_depth.png",
        "metrics.csv",
        "metrics.json",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval"]  # no temporary folder left
    data = json.loads((out / "metrics.json").read_text())
    assert data["format"] == "selftof-evaluation" and data["frames"] == 20
    assert data["input"] == {"path": str(dataset), "kind": "dataset"}
    assert data["settings"]["drop_rates"] == [0.0, 0.4]
    assert len(data["results"]) == 3 * 5  # 3 baselines x (all, in zone; all, in, out of zone)
    curve = data["error_vs_depth"]["curves"][0]
    assert len(curve["abs_rel"]) == len(data["error_vs_depth"]["bin_edges_m"]) - 1
    csv_lines = (out / "metrics.csv").read_text().splitlines()
    assert csv_lines[0].startswith("method,label,scale_aware") and len(csv_lines) == 16
    assert "guided" in summary.table and "lower is better" in summary.table
    # The zone hold-out of every method, with the truth on the hidden zones beside it.
    holdout = {row["method"]: row for row in data["zone_holdout"]}
    assert list(holdout) == ["nearest", "bilinear", "guided"]
    for row in holdout.values():
        assert row["zones"] > 0 and row["frames"] > 0
        assert 0 < row["abs_rel"] < 1 and 0 < row["true_abs_rel"] < 1
    assert holdout["nearest"]["abs_rel"] > holdout["guided"]["abs_rel"]
    assert "zone hold-out" in summary.table and "true_abs_rel" in summary.table


def test_same_seed_same_bytes_other_seed_other_masks(dataset: Path, tmp_path: Path) -> None:
    cfg = EvaluateConfig(drop_rates=(0.0, 0.4), seed=11, figure_frames=0)
    a = run_evaluation(dataset, cfg, out_dir=tmp_path / "a").out_dir / "metrics.json"
    b = run_evaluation(dataset, cfg, out_dir=tmp_path / "b").out_dir / "metrics.json"
    assert a.read_bytes() == b.read_bytes()
    other = EvaluateConfig(drop_rates=(0.0, 0.4), seed=12, figure_frames=0)
    c = run_evaluation(dataset, other, out_dir=tmp_path / "c").out_dir / "metrics.json"
    rows_a = json.loads(a.read_text())["results"]
    rows_c = json.loads(c.read_text())["results"]
    assert rows_a[:6] == rows_c[:6]  # no drop: the seed does not matter
    assert rows_a[6:] != rows_c[6:]


def test_a_log_evaluates_like_its_ingested_dataset(dataset: Path, tmp_path: Path) -> None:
    log = dataset.parent / "session.mcap"
    cfg = EvaluateConfig(drop_rates=(0.2,), figure_frames=1)
    from_log = run_evaluation(log, cfg, out_dir=tmp_path / "log", ingest=ingest_config(128))  # type: ignore[arg-type]
    from_ds = run_evaluation(dataset, cfg, out_dir=tmp_path / "ds")
    assert from_log.evaluation.rows == from_ds.evaluation.rows
    data = json.loads((tmp_path / "log" / "metrics.json").read_text())
    assert data["input"]["kind"] == "log" and data["input"]["ingest"]["layout"]["width"] == 128
    assert not (tmp_path / "log" / "dataset").exists()
    assert default_output(log) == log.parent / "session.mcap.eval"


def test_a_log_without_ground_truth_gets_the_zone_holdout(dataset: Path, tmp_path: Path) -> None:
    import dataclasses

    cfg = ingest_config(64)
    no_gt = dataclasses.replace(cfg, topics=dataclasses.replace(cfg.topics, gt="none"))  # type: ignore[attr-defined]
    log = dataset.parent / "session.mcap"
    summary = run_evaluation(
        log, EvaluateConfig(holdout_max_frames=6), out_dir=tmp_path / "e", ingest=no_gt
    )
    assert summary.evaluation is None
    assert [row.method for row in summary.holdout_rows] == ["nearest", "bilinear", "guided"]
    assert all(row.metrics and row.metrics["zones"] > 0 for row in summary.holdout_rows)
    assert "zone hold-out" in summary.table and "no ground-truth depth" in summary.table
    data = json.loads((tmp_path / "e" / "metrics.json").read_text())
    assert data["results"] == [] and len(data["zone_holdout"]) == 3
    assert sorted(p.name for p in (tmp_path / "e").iterdir()) == ["metrics.json"]
    # With the hold-out off there is nothing to score: refused, nothing written.
    with pytest.raises(InputError, match="ground-truth"):
        run_evaluation(
            log, EvaluateConfig(holdout_max_frames=0), out_dir=tmp_path / "off", ingest=no_gt
        )
    assert not (tmp_path / "off").exists()


def test_the_trained_model_is_a_method(dataset: Path, model_run: Path, tmp_path: Path) -> None:
    # The model was trained at 64x64: the 128x128 frames are resized for it and back.
    cfg = EvaluateConfig(
        methods=("selftof", "nearest"), drop_rates=(0.0, 0.4), figure_frames=1, max_frames=4
    )
    first = run_evaluation(dataset, cfg, out_dir=tmp_path / "a", model=model_run, device="cpu")
    rows = [r for r in first.evaluation.rows if r.method == "selftof"]
    assert [r.label for r in rows] == ["selftof"] * 5 and all(r.scale_aware for r in rows)
    assert all(r.metrics is not None and np.isfinite(r.metrics["abs_rel"]) for r in rows)
    data = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert data["model"]["preset"] == "selftof" and data["model"]["step"] == 1
    assert len(data["model"]["sha256"]) == 64
    again = run_evaluation(dataset, cfg, out_dir=tmp_path / "b", model=model_run, device="cpu")
    assert (tmp_path / "a" / "metrics.json").read_bytes() == (
        again.out_dir / "metrics.json"
    ).read_bytes()


def _loaded(preset: str, grid: tuple[int, int] = (8, 8)) -> LoadedModel:
    torch.manual_seed(0)
    config = model_preset(preset, grid=grid)
    net = build_depth_net(config).eval()
    return LoadedModel(net, config, (64, 64), Path("untrained.pt"), "0" * 64, 0, {})


def test_a_scale_ambiguous_model_is_median_scaled(dataset: Path) -> None:
    method = ModelEstimator(_loaded("monodepth2"), grid=(8, 8))
    assert not method.scale_aware and method.label == "monodepth2 (median-scaled)"
    frames = GroundTruthFrames(dataset)
    cfg = EvaluateConfig(max_frames=2, figure_frames=0)
    row = evaluate_frames(frames, [method], cfg).rows[0]
    assert row.region == "all" and not row.scale_aware and row.metrics is not None
    assert 0 < row.metrics["abs_rel"] < 1.0  # median scaling brings even an untrained net near


def test_a_model_of_another_zone_grid_is_refused() -> None:
    with pytest.raises(UsageError, match="4x4 zone grid"):
        ModelEstimator(_loaded("selftof", (4, 4)), grid=(8, 8))


def test_output_refusals(dataset: Path, tmp_path: Path) -> None:
    cfg = EvaluateConfig(figure_frames=0, max_frames=2)
    out = tmp_path / "eval"
    run_evaluation(dataset, cfg, out_dir=out)
    stamp = (out / "metrics.json").read_bytes()
    with pytest.raises(UsageError, match="--force"):
        run_evaluation(dataset, cfg, out_dir=out)
    run_evaluation(dataset, EvaluateConfig(figure_frames=0, max_frames=3), out_dir=out, force=True)
    assert json.loads((out / "metrics.json").read_text())["frames"] == 3
    assert (out / "metrics.json").read_bytes() != stamp
    other = tmp_path / "photos"
    other.mkdir()
    (other / "keep.jpg").write_bytes(b"x")
    with pytest.raises(UsageError, match="other content"):
        run_evaluation(dataset, cfg, out_dir=other, force=True)
    assert (other / "keep.jpg").read_bytes() == b"x"
    with pytest.raises(UsageError, match="lies inside the input"):
        run_evaluation(dataset, cfg, out_dir=dataset / "eval")
    with pytest.raises(UsageError, match="--model"):
        run_evaluation(dataset, EvaluateConfig(methods=("selftof",)), out_dir=tmp_path / "m")
    with pytest.raises(UsageError, match="unknown method"):
        run_evaluation(dataset, EvaluateConfig(methods=("cubic",)), out_dir=tmp_path / "m")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval", "photos"]


def test_a_failure_midway_leaves_the_old_results(dataset: Path, tmp_path: Path) -> None:
    class Broken(Oracle):
        def estimate(self, frames):  # type: ignore[no-untyped-def]
            raise RuntimeError("boom")

    cfg = EvaluateConfig(figure_frames=0, max_frames=2)
    out = tmp_path / "eval"
    run_evaluation(dataset, cfg, out_dir=out)
    before = (out / "metrics.json").read_bytes()
    with pytest.raises(RuntimeError, match="boom"):
        run_evaluation(dataset, cfg, out_dir=out, force=True, methods=[Broken(dataset)])
    assert (out / "metrics.json").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval"]


def test_a_perfect_method_through_the_whole_pipeline(dataset: Path, tmp_path: Path) -> None:
    cfg = EvaluateConfig(methods=("nearest",), drop_rates=(0.0, 0.2), figure_frames=0)
    summary = run_evaluation(dataset, cfg, out_dir=tmp_path / "e", methods=[Oracle(dataset)])
    data = json.loads((tmp_path / "e" / "metrics.json").read_text())
    oracle = [r for r in data["results"] if r["method"] == "oracle"]
    assert len(oracle) == 5
    assert all(r["abs_rel"] == 0.0 and r["a1"] == 1.0 for r in oracle)
    assert "oracle" in summary.table
