"""Choose (source, target, source) frame triplets, drop still ones, split off validation."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from selftof.data.sync import nearest

__all__ = ["SPLIT_CODES", "motion", "select_triplets", "split_by_time", "val_frames"]

SPLIT_CODES = {"train": 0, "val": 1}
_NS_PER_S = 1_000_000_000


def select_triplets(
    stamps_ns: npt.NDArray[np.int64], stride: int, offset_s: float, offset_tolerance: float
) -> tuple[npt.NDArray[np.int64], int]:
    """Return triplets of positions into the sorted `stamps_ns` of one sequence, and how many
    targets had no source frame near enough.

    Targets are every `stride`-th frame; their sources are the frames nearest to `offset_s`
    before and after, accepted when off by at most `offset_tolerance * offset_s`. Rows are
    [earlier source, target, later source]; (M, 3) int64.
    """
    if stride < 1:
        raise ValueError(f"stride must be at least 1, got {stride}")
    empty = np.zeros((0, 3), np.int64)
    targets = np.arange(0, stamps_ns.size, stride, dtype=np.int64)
    if targets.size == 0:
        return empty, 0
    offset_ns = round(offset_s * _NS_PER_S)
    tolerance_ns = offset_tolerance * offset_ns
    t = stamps_ns[targets]
    before, off_before = nearest(t - offset_ns, stamps_ns)
    after, off_after = nearest(t + offset_ns, stamps_ns)
    ok = (
        (np.abs(off_before) <= tolerance_ns)
        & (np.abs(off_after) <= tolerance_ns)
        & (before < targets)
        & (after > targets)
    )
    rows = np.stack([before, targets, after], axis=1)[ok]
    return rows.astype(np.int64), int(targets.size - np.count_nonzero(ok))


def motion(
    images: npt.NDArray[np.uint8], triplets: npt.NDArray[np.int64]
) -> npt.NDArray[np.float32]:
    """Return per triplet the smaller mean absolute difference, in [0, 1], between the target
    and each source, over all pixels and RGB channels. `images` is (N, H, W, 3) uint8,
    `triplets` (M, 3) rows into it."""
    import cv2

    out = np.empty(len(triplets), np.float32)
    for i, (prev, target, nxt) in enumerate(triplets):
        t = np.ascontiguousarray(images[target])
        d_prev = cv2.norm(np.ascontiguousarray(images[prev]), t, cv2.NORM_L1)
        d_next = cv2.norm(np.ascontiguousarray(images[nxt]), t, cv2.NORM_L1)
        out[i] = min(d_prev, d_next) / (255.0 * t.size)
    return out


def split_by_time(
    triplets: npt.NDArray[np.int64], stamps_ns: npt.NDArray[np.int64], val_fraction: float
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.uint8], int]:
    """Split one sequence's triplets into train and validation by time.

    The last `val_fraction` of the triplets (by target time) are validation; training triplets
    that reach into the validation frames are dropped, so the two share no frame. Returns the
    kept triplets, their split codes (`SPLIT_CODES`) and how many were dropped.
    """
    m = len(triplets)
    n_val = round(m * val_fraction) if val_fraction > 0.0 else 0
    if n_val == 0 or m < 2:
        return triplets, np.zeros(m, np.uint8), 0
    n_val = min(n_val, m - 1)
    order = np.argsort(stamps_ns[triplets[:, 1]], kind="stable")
    triplets = triplets[order]
    val = triplets[m - n_val :]
    first_val_ns = stamps_ns[val].min()
    train = triplets[: m - n_val]
    keep = stamps_ns[train].max(axis=1) < first_val_ns
    kept = np.concatenate([train[keep], val])
    codes = np.concatenate(
        [
            np.full(int(keep.sum()), SPLIT_CODES["train"], np.uint8),
            np.full(n_val, SPLIT_CODES["val"], np.uint8),
        ]
    )
    return kept, codes, int(np.count_nonzero(~keep))


def val_frames(
    stamp_ns: npt.NDArray[np.int64],
    sequence: npt.NDArray[np.int32],
    triplets: npt.NDArray[np.int64],
    split: npt.NDArray[np.uint8],
) -> npt.NDArray[np.bool_]:
    """Return (N,) True for the frames in the validation time span of their log.

    In each sequence (log), frames from the first frame of its first validation triplet on are
    validation, earlier ones training; a sequence without validation triplets is all training.
    So a frame-wise split (evaluation, supervised frame samples) never uses for training a frame
    that a validation triplet uses.
    """
    val = np.zeros(len(stamp_ns), bool)
    val_rows = np.unique(np.asarray(triplets[split == SPLIT_CODES["val"]], np.int64))
    for seq in np.unique(sequence[val_rows]) if val_rows.size else ():
        start = stamp_ns[val_rows[sequence[val_rows] == seq]].min()
        val |= (sequence == seq) & (stamp_ns >= start)
    return val
