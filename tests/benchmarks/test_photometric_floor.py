"""benchmarks/photometric_floor.py: the true depth sits at the photometric floor a wrong depth is
above, the falls are shares of the start's, and the table states each gap."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import photometric_floor


def test_a_wrong_depth_is_above_the_true_depths_photometric_error(tiny_dataset: Path) -> None:
    items = photometric_floor.session_triplets(tiny_dataset)
    images = torch.stack([it["images"] for it in items])
    K = torch.stack([it["K"] for it in items])
    truth = torch.stack([it["gt_depth_m"] for it in items])
    poses = torch.stack([it["world_T_cam"] for it in items])
    errors = photometric_floor.photometric_errors(
        images, K, poses, truth, {"same": truth.clone(), "far": truth * 1.5}
    )
    assert set(errors) == {"true", "same", "far"}
    assert errors["same"].equal(errors["true"])
    assert float(errors["far"].mean()) > 1.05 * float(errors["true"].mean())
    assert photometric_floor.abs_rel(truth * 1.5, truth) == pytest.approx(0.5, rel=1e-5)


def test_the_fall_and_its_standard_error() -> None:
    mean, se = photometric_floor.fall([0.10, 0.10], [0.098, 0.096])
    assert mean == pytest.approx(0.03) and se == pytest.approx(0.01)
    assert math.isinf(photometric_floor.fall([0.1], [0.09])[1])


def test_the_table_states_each_gap_and_the_abs_rel_change() -> None:
    row = {
        "session": "held-x",
        "triplets": 60,
        "photometric_true": 0.010,
        "photometric_start": 0.015,
        "photometric_last": 0.011,
        "abs_rel_start": 0.05,
        "abs_rel_last": 0.04,
    }
    plain = photometric_floor.markdown([row]).splitlines()
    assert plain[2] == (
        "| held-x | 60 | 0.01000 | 0.01500 (+50.0%) | 0.01100 (+10.0%) | 0.0500 | 0.0400 (-20.0%) |"
    )
    unmoved = photometric_floor.markdown([{**row, "steps": 0}]).splitlines()
    assert unmoved[2] == (
        "| held-x | 60 | 0.01000 | 0.01500 (+50.0%) | (no step) | 0.0500 | (no step) |"
    )
    falls = {
        "run_poses": (0.0077, 0.003),
        "realigned": (0.0108, 0.0025),
        "true_poses": (0.01, 0.0035),
    }
    table = photometric_floor.markdown([{**row, "val_falls": falls}]).splitlines()
    assert table[0].endswith("| true poses |")
    assert table[2].endswith("| +0.77% ± 0.30% | +1.08% ± 0.25% | +1.00% ± 0.35% |")
