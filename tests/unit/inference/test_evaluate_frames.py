"""The evaluation loop on a simulated session: ranking, perfect predictions, shared drop masks."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from unit.inference.evalkit import Oracle, Recorder, eval_dataset

from selftof.data.frames import GroundTruthFrames
from selftof.errors import UsageError
from selftof.evaluation.baselines import BASELINES, BaselineConfig
from selftof.evaluation.metrics import METRIC_NAMES, EvalProtocol
from selftof.evaluation.sparsity import drop_keep_mask
from selftof.inference.estimate import BaselineEstimator
from selftof.inference.evaluate import EvaluateConfig, evaluate_frames


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return eval_dataset(tmp_path_factory)


def _row(evaluation, method: str, rate: float = 0.0, region: str = "all"):  # type: ignore[no-untyped-def]
    (row,) = [
        r
        for r in evaluation.rows
        if r.method == method and r.drop_rate == rate and r.region == region
    ]
    return row


def test_baselines_rank_as_physics_says(dataset: Path) -> None:
    frames = GroundTruthFrames(dataset)
    methods = [BaselineEstimator(name, BaselineConfig()) for name in BASELINES]
    evaluation = evaluate_frames(frames, methods, EvaluateConfig(figure_frames=0))
    assert evaluation.frames == len(frames) == 20
    abs_rel = {m: _row(evaluation, m).metrics["abs_rel"] for m in BASELINES}  # type: ignore[index]
    # Interpolating between zone centres, or following image edges, beats repeating each zone.
    assert abs_rel["bilinear"] < abs_rel["nearest"]
    assert abs_rel["guided"] < abs_rel["nearest"]
    assert 0.0 < min(abs_rel.values()) < 0.2


def test_a_perfect_prediction_scores_perfectly_in_every_region(dataset: Path) -> None:
    frames = GroundTruthFrames(dataset)
    methods = [Oracle(dataset), Oracle(dataset, "ambiguous", scale=3.0, scale_aware=False)]
    cfg = EvaluateConfig(drop_rates=(0.0, 0.4), figure_frames=0)
    evaluation = evaluate_frames(frames, methods, cfg)
    for row in evaluation.rows:
        assert row.frames > 0 and row.metrics is not None, row
        # float32 ground truth times 3 and back: rounding only.
        tol = 0.0 if row.scale_aware else 1e-6
        assert row.metrics["abs_rel"] <= tol and row.metrics["rmse"] <= tol
        assert row.metrics["a1"] == row.metrics["a3"] == 1.0
    ambiguous = _row(evaluation, "ambiguous")
    assert not ambiguous.scale_aware and ambiguous.to_dict()["median_scaled"] is True
    # Median scaling is per image over all pixels, before the regions are cut.
    assert _row(evaluation, "ambiguous", 0.4, "out_of_zone").metrics["abs_rel"] <= 1e-6  # type: ignore[index]


def test_every_method_sees_the_same_seeded_drop_mask(dataset: Path) -> None:
    frames = GroundTruthFrames(dataset)
    a, b = Recorder("a", dataset), Recorder("b", dataset)
    cfg = EvaluateConfig(drop_rates=(0.4,), seed=7, batch_size=3, figure_frames=0)
    evaluate_frames(frames, [a, b], cfg)
    assert len(a.seen) == len(b.seen) == len(frames)
    full = frames.batch(frames.rows)
    dropped = 0
    for (row_a, valid_a, zones_a), (row_b, valid_b, zones_b) in zip(a.seen, b.seen, strict=True):
        assert row_a == row_b
        np.testing.assert_array_equal(valid_a, valid_b)
        np.testing.assert_array_equal(zones_a, zones_b)
        i = int(np.flatnonzero(full.rows == row_a)[0])
        expected = full.tof_valid[i] & drop_keep_mask(full.tof_valid[i], 0.4, 7, row_a)
        np.testing.assert_array_equal(valid_a, expected)
        assert (zones_a[~valid_a] == 0).all() and valid_a.any()
        dropped += int(full.tof_valid[i].sum() - valid_a.sum())
    assert 0.3 < dropped / full.tof_valid.sum() < 0.5


def test_dropping_zones_hurts_out_of_zone_pixels_most(dataset: Path) -> None:
    frames = GroundTruthFrames(dataset)
    cfg = EvaluateConfig(drop_rates=(0.0, 0.4), figure_frames=0)
    evaluation = evaluate_frames(frames, [BaselineEstimator("nearest", BaselineConfig())], cfg)
    regions = [(r.drop_rate, r.region) for r in evaluation.rows]
    assert regions == [
        (0.0, "all"),
        (0.0, "in_zone"),
        (0.4, "all"),
        (0.4, "in_zone"),
        (0.4, "out_of_zone"),
    ]
    clean = _row(evaluation, "nearest").metrics["abs_rel"]  # type: ignore[index]
    kept = _row(evaluation, "nearest", 0.4, "in_zone").metrics["abs_rel"]  # type: ignore[index]
    lost = _row(evaluation, "nearest", 0.4, "out_of_zone").metrics["abs_rel"]  # type: ignore[index]
    assert lost > 1.5 * kept and lost > clean
    assert set(evaluation.rows[0].metrics or {}) == set(METRIC_NAMES)


def test_frames_without_a_valid_zone_are_skipped_for_every_method(
    dataset: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    valid = np.load(copy / "tof_valid.npy")
    valid[:3] = False
    np.save(copy / "tof_valid.npy", valid)
    frames = GroundTruthFrames(copy)
    methods = [Oracle(copy), BaselineEstimator("bilinear", BaselineConfig())]
    evaluation = evaluate_frames(frames, methods, EvaluateConfig(figure_frames=0))
    assert evaluation.frames == len(frames) - 3 and evaluation.frames_without_zones == 3
    assert {r.frames for r in evaluation.rows} == {len(frames) - 3}


def test_snapshots_and_depth_bins(dataset: Path) -> None:
    frames = GroundTruthFrames(dataset)
    cfg = EvaluateConfig(drop_rates=(0.0, 0.2), figure_frames=2, max_frames=5, depth_bin_m=0.5)
    evaluation = evaluate_frames(
        frames, [Oracle(dataset), BaselineEstimator("nearest", BaselineConfig())], cfg
    )
    assert evaluation.frames == 5
    assert [(s.row, s.drop_rate) for s in evaluation.snapshots] == [
        (0, 0.0),
        (0, 0.2),
        (19, 0.0),
        (19, 0.2),
    ]
    snap = evaluation.snapshots[1]
    assert not (snap.tof_valid & snap.dropped).any() and snap.dropped.any()
    assert snap.abs_rel["oracle"] == 0.0
    assert evaluation.depth_edges_m[1] - evaluation.depth_edges_m[0] == 0.5
    bins = evaluation.depth_bins[("oracle", 0.0)]
    used = bins.pixels > 0
    assert used.any() and (bins.abs_rel()[used] == 0.0).all()
    assert bins.pixels.sum() == evaluation.depth_bins[("nearest", 0.2)].pixels.sum()


def test_config_refuses_what_cannot_be_evaluated() -> None:
    for changes in (
        {"methods": ()},
        {"methods": ("nearest", "nearest")},
        {"drop_rates": (1.0,)},
        {"drop_rates": ()},
        {"split": "test"},
        {"max_frames": 0},
        {"baselines": BaselineConfig(guided_radius_px=0)},
        {"protocol": EvalProtocol(median_scale=True)},
    ):
        with pytest.raises(UsageError):
            EvaluateConfig(**changes)  # type: ignore[arg-type]
