"""Relative-pose errors: zero for the truth, the angle of a known perturbation otherwise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from selftof.evaluation.pose import (
    PoseErrors,
    PoseRow,
    format_pose_table,
    pose_errors,
    pose_rows_to_csv,
    relative_pose,
    rotation_error_deg,
    source_relative_poses,
    translation_direction_error_deg,
)
from selftof.geometry.errors import ShapeError


def _rotation(axis: tuple[float, float, float], angle_deg: float) -> np.ndarray:
    """Rodrigues' formula: the rotation by `angle_deg` about `axis`."""
    k = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    skew = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = math.radians(angle_deg)
    return np.eye(3) + math.sin(a) * skew + (1 - math.cos(a)) * skew @ skew


def _pose(rotation: np.ndarray, translation: tuple[float, float, float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def _random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack(
        [
            _pose(
                _rotation(tuple(rng.normal(size=3)), rng.uniform(0, 90)), tuple(rng.normal(size=3))
            )
            for _ in range(n)
        ]
    )


def test_identical_poses_have_zero_errors() -> None:
    poses = _random_poses(5)
    errors = pose_errors(poses, poses.copy())
    np.testing.assert_allclose(errors.rot_deg, 0.0, atol=1e-5)
    np.testing.assert_allclose(errors.tr_deg, 0.0, atol=1e-5)


@pytest.mark.parametrize("angle", [0.5, 3.0, 30.0, 179.0])
def test_a_known_rotation_perturbation_gives_its_angle(angle: float) -> None:
    truth = _random_poses(4, seed=1)
    perturbed = truth.copy()
    for i, axis in enumerate([(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 2, 3)]):
        # Turn the predicted rotation by `angle` about any axis; the translation stays.
        perturbed[i, :3, :3] = truth[i, :3, :3] @ _rotation(axis, angle)
    errors = pose_errors(perturbed, truth)
    np.testing.assert_allclose(errors.rot_deg, angle, atol=1e-4)
    np.testing.assert_allclose(errors.tr_deg, 0.0, atol=1e-5)


def test_a_known_translation_direction_change_gives_its_angle() -> None:
    truth = _pose(_rotation((0, 1, 0), 10), (0.3, 0.0, 0.0))
    turned = truth.copy()
    # 25 degrees off in the x-z plane, and 4 times longer: the length does not count.
    a = math.radians(25)
    turned[:3, 3] = 4 * 0.3 * np.array([math.cos(a), 0.0, math.sin(a)])
    errors = pose_errors(turned, truth)
    assert errors.rot_deg[0] == pytest.approx(0.0, abs=1e-5)
    assert errors.tr_deg[0] == pytest.approx(25.0, abs=1e-6)
    opposite = truth.copy()
    opposite[:3, 3] *= -1
    assert pose_errors(opposite, truth).tr_deg[0] == pytest.approx(180.0)


def test_a_translation_without_direction_is_left_out() -> None:
    assert np.isnan(translation_direction_error_deg([[0, 0, 0]], [[1, 0, 0]])[0])
    errors = PoseErrors(np.array([1.0, 3.0]), np.array([np.nan, 10.0]))
    assert errors.summary() == {
        "rot_deg": 2.0,
        "rot_deg_median": 2.0,
        "tr_deg": 10.0,
        "tr_deg_median": 10.0,
    }
    assert PoseErrors(np.zeros(0), np.zeros(0)).summary() is None


def test_relative_pose_maps_target_points_into_the_source_camera() -> None:
    world_T_tgt, world_T_src = _random_poses(2, seed=4)
    src_T_tgt = relative_pose(world_T_tgt, world_T_src)[0]
    point_tgt = np.array([0.2, -0.1, 2.0, 1.0])
    point_world = world_T_tgt @ point_tgt
    np.testing.assert_allclose(src_T_tgt @ point_tgt, np.linalg.inv(world_T_src) @ point_world)
    assert rotation_error_deg(relative_pose(world_T_tgt, world_T_tgt), np.eye(4))[0] < 1e-5


def test_rows_print_and_write_csv() -> None:
    rows = [
        PoseRow(
            "selftof",
            "td-dc",
            0.0,
            3,
            6,
            {"rot_deg": 1.5, "rot_deg_median": 1.0, "tr_deg": 20.0, "tr_deg_median": float("nan")},
        ),
        PoseRow("selftof", "td-dc", 0.2, 0, 0, None),
    ]
    assert rows[0].to_dict()["tr_deg_median"] is None
    table = format_pose_table(rows, "title")
    assert table.splitlines()[0] == "title"
    assert "1.500" in table and "20.000" in table
    csv = pose_rows_to_csv(rows).splitlines()
    assert (
        csv[0]
        == "method,label,drop_rate,triplets,pairs,rot_deg,rot_deg_median,tr_deg,tr_deg_median"
    )
    assert csv[1] == "selftof,td-dc,0.0,3,6,1.5,1.0,20.0,"
    assert csv[2] == "selftof,td-dc,0.2,0,0,,,,"


def test_shapes_are_checked() -> None:
    with pytest.raises(ShapeError, match="4, 4"):
        pose_errors(np.eye(3), np.eye(3))
    with pytest.raises(ShapeError, match="differ"):
        pose_errors(np.stack([np.eye(4)] * 2), np.eye(4))


def test_source_relative_poses_gives_each_sources_src_T_tgt_in_order() -> None:
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (2, 3, 1, 1))
    poses[:, :, :3, 3] = rng.normal(size=(2, 3, 3))  # cameras translated only
    out = source_relative_poses(poses)
    assert out.shape == (4, 4, 4)
    for n in range(2):
        for k, slot in enumerate((0, 2)):
            expected = poses[n, 1, :3, 3] - poses[n, slot, :3, 3]  # target in the source frame
            np.testing.assert_allclose(out[k * 2 + n, :3, 3], expected)
    with pytest.raises(ShapeError, match="N, 3, 4, 4"):
        source_relative_poses(poses[:, :2])
