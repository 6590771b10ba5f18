"""The supervised relative-pose loss: angle and metres, NaN poses left out; mirrored poses."""

from __future__ import annotations

import math

import torch

from selftof.geometry.pose import compose, invert_se3
from selftof.losses.pose import relative_pose_loss
from selftof.train.augment import hflip_sample


def _pose(angle_z: float, t: tuple[float, float, float]) -> torch.Tensor:
    c, s = math.cos(angle_z), math.sin(angle_z)
    pose = torch.eye(4)
    pose[:2, :2] = torch.tensor([[c, -s], [s, c]])
    pose[:3, 3] = torch.tensor(t)
    return pose


def test_equal_poses_cost_nothing_and_errors_are_angle_and_metres() -> None:
    gt = torch.stack([_pose(0.02, (0.05, 0.0, 0.01)), _pose(-0.01, (0.0, 0.02, 0.0))])
    same = relative_pose_loss(gt.clone(), gt)
    assert float(same.total) < 1e-5
    rotated = torch.stack([compose(g, _pose(0.1, (0.0, 0.0, 0.0))) for g in gt])
    rot = relative_pose_loss(rotated, gt)
    assert math.isclose(float(rot.rotation_rad), 2 * math.sin(0.05), rel_tol=1e-4)
    assert float(rot.translation_m) < 1e-5
    shifted = gt.clone()
    shifted[:, :3, 3] += torch.tensor([0.03, 0.04, 0.0])
    tr = relative_pose_loss(shifted, gt, translation_weight=2.0)
    assert math.isclose(float(tr.translation_m), 0.05, rel_tol=1e-4)
    assert math.isclose(float(tr.total), float(tr.rotation_rad) + 2 * 0.05, rel_tol=1e-4)


def test_pairs_without_a_true_pose_are_left_out() -> None:
    gt = torch.stack([_pose(0.0, (0.1, 0.0, 0.0)), torch.full((4, 4), float("nan"))])
    pred = torch.stack([_pose(0.0, (0.0, 0.0, 0.0)), _pose(1.0, (5.0, 5.0, 5.0))])
    pred.requires_grad_(True)
    terms = relative_pose_loss(pred, gt)
    assert math.isclose(float(terms.translation_m.detach()), 0.1, rel_tol=1e-4)
    none = relative_pose_loss(pred, torch.full((2, 4, 4), float("nan")))
    assert float(none.total.detach()) == 0.0
    none.total.backward()  # still attached to the graph
    assert pred.grad is not None and torch.isfinite(pred.grad).all()


def test_a_mirrored_sample_has_the_mirrored_relative_motion() -> None:
    world_T_cam = torch.stack(
        [_pose(0.1 * i, (0.05 * i, 0.01 * i, -0.02 * i)) for i in range(3)]
    ).double()
    sample = {
        "images": torch.rand(3, 3, 8, 8),
        "K": torch.eye(3),
        "world_T_cam": world_T_cam,
    }
    flipped = hflip_sample(sample)["world_T_cam"]
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))
    for src in (0, 2):
        rel = compose(invert_se3(world_T_cam[src]), world_T_cam[1])
        rel_flipped = compose(invert_se3(flipped[src]), flipped[1])
        torch.testing.assert_close(rel_flipped, mirror @ rel @ mirror)
        assert math.isclose(float(torch.det(rel_flipped[:3, :3])), 1.0, abs_tol=1e-6)
        # x translation changes sign, a rotation about z changes direction.
        assert math.isclose(float(rel_flipped[0, 3]), -float(rel[0, 3]), abs_tol=1e-12)
