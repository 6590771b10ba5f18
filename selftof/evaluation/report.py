"""Evaluation results as records, and their forms: the paper-style table, CSV and JSON.

A result row is one (method, drop rate, region) with the mean of its per-image metrics. Regions
(the paper's sparsity study reports valid and missing zones apart):

- `all`: every pixel with valid ground truth (the model input is the zone region);
- `in_zone`: pixels of zones that are valid after the drop;
- `out_of_zone`: pixels of zones the drop removed (only for drop rates above 0).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from selftof.errors import UsageError
from selftof.evaluation.metrics import METRIC_NAMES, EvalProtocol, evaluated_pixels

__all__ = [
    "HIGHER_IS_BETTER",
    "REGIONS",
    "REGION_TEXT",
    "BestClassic",
    "DepthBinErrors",
    "MetricRow",
    "best_classic",
    "format_best_classic",
    "format_table",
    "rate_text",
    "rows_to_csv",
]

REGIONS: tuple[str, ...] = ("all", "in_zone", "out_of_zone")
"""The pixel sets a row can cover."""
REGION_TEXT: dict[str, str] = {
    "all": "all",
    "in_zone": "in-zone",
    "out_of_zone": "out-of-zone",
}
"""Short names of the regions in tables and figures."""
HIGHER_IS_BETTER: frozenset[str] = frozenset({"a1", "a2", "a3"})
"""Metrics where larger is better; lower is better for the rest."""

# Paper tables print three decimals.
_DECIMALS = 3


@dataclass(frozen=True)
class MetricRow:
    """The mean metrics of one method at one drop rate over one region."""

    method: str
    """Method key (`selftof`, `nearest`, `bilinear`, `guided`, ...)."""
    label: str
    """What tables and figures call it (e.g. `monodepth2 (median-scaled)`)."""
    scale_aware: bool
    """False for methods evaluated after per-image median scaling."""
    drop_rate: float
    region: str
    frames: int
    """Images that had pixels in the region (the metrics are their mean)."""
    metrics: Mapping[str, float] | None
    """METRIC_NAMES to values; None when no image had pixels in the region."""

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict (metrics null when there are none)."""
        out: dict[str, Any] = {
            "method": self.method,
            "label": self.label,
            "scale_aware": self.scale_aware,
            "median_scaled": not self.scale_aware,
            "drop_rate": self.drop_rate,
            "region": self.region,
            "frames": self.frames,
        }
        for name in METRIC_NAMES:
            out[name] = None if self.metrics is None else float(self.metrics[name])
        return out


@dataclass(frozen=True)
class BestClassic:
    """The best classic method at one drop rate and region, and every other method against it."""

    drop_rate: float
    region: str
    method: str
    """Key of the classic method with the lowest abs_rel there."""
    abs_rel: float
    ratios: Mapping[str, float]
    """Method key (the non-classic ones) to its abs_rel / the best classic abs_rel."""

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {
            "drop_rate": self.drop_rate,
            "region": self.region,
            "method": self.method,
            "abs_rel": self.abs_rel,
            "ratios": dict(self.ratios),
        }


def best_classic(rows: Sequence[MetricRow], classic: Iterable[str]) -> list[BestClassic]:
    """Return, per (drop rate, region), the classic method (keys in `classic`) with the lowest
    mean abs_rel, and each other method's abs_rel as a multiple of it (below 1: better)."""
    classic = set(classic)
    out = []
    keys = sorted(
        {(r.drop_rate, r.region) for r in rows}, key=lambda k: (k[0], REGIONS.index(k[1]))
    )
    for rate, region in keys:
        group = [r for r in rows if (r.drop_rate, r.region) == (rate, region) and r.metrics]
        scored = [r for r in group if r.method in classic]
        if not scored:
            continue
        best = min(scored, key=lambda r: float(r.metrics["abs_rel"]))  # type: ignore[index]
        value = float(best.metrics["abs_rel"])  # type: ignore[index]
        ratios = {
            r.method: float(r.metrics["abs_rel"]) / value  # type: ignore[index]
            for r in group
            if r.method not in classic and value > 0
        }
        out.append(BestClassic(rate, region, best.method, value, ratios))
    return out


def format_best_classic(results: Sequence[BestClassic], labels: Mapping[str, str]) -> str:
    """Return one line per (drop rate, region): the best classic method and the others' ratio."""
    lines = []
    for b in results:
        ratios = ", ".join(f"{labels.get(k, k)} {v:.3f}x" for k, v in b.ratios.items())
        lines.append(
            f"best classic at SR {rate_text(b.drop_rate)}, {REGION_TEXT.get(b.region, b.region)}: "
            f"{labels.get(b.method, b.method)} (abs_rel {b.abs_rel:.4f})"
            + (f"; abs_rel against it: {ratios}" if ratios else "")
        )
    return "\n".join(lines)


class DepthBinErrors:
    """Pixel-averaged abs_rel per ground-truth depth bin, accumulated over frames."""

    def __init__(self, edges_m: npt.ArrayLike) -> None:
        self.edges_m = np.asarray(edges_m, np.float64)
        if self.edges_m.ndim != 1 or len(self.edges_m) < 2 or np.any(np.diff(self.edges_m) <= 0):
            raise UsageError("bin edges must be an increasing 1-D sequence of two or more")
        bins = len(self.edges_m) - 1
        self.abs_rel_sum = np.zeros(bins, np.float64)
        self.pixels = np.zeros(bins, np.int64)

    def add(
        self,
        pred_m: npt.ArrayLike,
        gt_m: npt.ArrayLike,
        protocol: EvalProtocol,
        mask: npt.ArrayLike | None = None,
    ) -> None:
        """Add one (H, W) prediction (already scaled) against its ground truth.

        The pixels and the clamping are the protocol's, as in `depth_metrics`.
        """
        pred = np.asarray(pred_m, np.float64)
        gt = np.asarray(gt_m, np.float64)
        keep = evaluated_pixels(pred, gt, protocol, mask)
        g = gt[keep]
        p = np.clip(pred[keep], protocol.min_depth_m, protocol.max_depth_m)
        index = np.searchsorted(self.edges_m, g, side="right") - 1
        inside = (index >= 0) & (index < len(self.pixels))
        bins = len(self.pixels)
        self.abs_rel_sum += np.bincount(
            index[inside], weights=np.abs(g - p)[inside] / g[inside], minlength=bins
        )
        self.pixels += np.bincount(index[inside], minlength=bins)

    def abs_rel(self) -> npt.NDArray[np.float64]:
        """Return (bins,) the mean abs_rel of each bin, NaN for an empty bin."""
        out = np.full(len(self.pixels), np.nan)
        has = self.pixels > 0
        out[has] = self.abs_rel_sum[has] / self.pixels[has]
        return out

    def to_dict(self) -> dict[str, Any]:
        """Return `abs_rel` (null for empty bins) and `pixels` per bin, JSON-ready."""
        return {
            "abs_rel": [None if math.isnan(v) else float(v) for v in self.abs_rel()],
            "pixels": [int(n) for n in self.pixels],
        }


def rate_text(rate: float) -> str:
    """Return a drop rate as the paper prints it (0.0, 0.2, 0.4; more digits only if needed)."""
    return f"{rate:.1f}" if round(rate, 1) == rate else f"{rate:g}"


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.{_DECIMALS}f}"


def format_table(rows: Sequence[MetricRow], title: str = "") -> str:
    """Return the rows as a text table laid out like the paper's (method, SA, SR, metrics).

    SA: scale-aware (No = median-scaled per image); SR: the zone drop rate; `pixels`: the region.
    Rows are grouped by drop rate and region, a rule between groups.
    """
    label_w = max([len("method"), *(len(r.label) for r in rows)])
    head = f"{'method':<{label_w}}  {'SA':<3}  {'SR':>4}  {'pixels':<11}  {'frames':>6}"
    metric_w = max(len(n) for n in METRIC_NAMES) + 1
    lower = [n for n in METRIC_NAMES if n not in HIGHER_IS_BETTER]
    higher = [n for n in METRIC_NAMES if n in HIGHER_IS_BETTER]
    groups = " " * len(head) + _span("lower is better", len(lower) * (metric_w + 1))
    groups += _span("higher is better", len(higher) * (metric_w + 1))
    names = head + "".join(f" {n:>{metric_w}}" for n in METRIC_NAMES)
    rule = "-" * len(names)
    lines = [title] if title else []
    lines += [groups.rstrip(), names, rule]
    previous: tuple[float, str] | None = None
    for r in rows:
        key = (r.drop_rate, r.region)
        if previous is not None and key != previous:
            lines.append(rule)
        previous = key
        values = r.metrics or {}
        cells = "".join(f" {_cell(values.get(n)):>{metric_w}}" for n in METRIC_NAMES)
        lines.append(
            f"{r.label:<{label_w}}  {'Yes' if r.scale_aware else 'No':<3}  "
            f"{rate_text(r.drop_rate):>4}  "
            f"{REGION_TEXT.get(r.region, r.region):<11}  {r.frames:>6}" + cells
        )
    return "\n".join(lines)


def _span(text: str, width: int) -> str:
    """Return ` |-- text --|` filling `width` characters (a header over a group of columns)."""
    inner = width - 3
    if inner < len(text) + 2:
        return f" {text:^{width - 1}}"
    dashes = inner - len(text) - 2
    return f" |{'-' * (dashes // 2)} {text} {'-' * (dashes - dashes // 2)}|"


def rows_to_csv(rows: Iterable[MetricRow]) -> str:
    """Return the rows as CSV text with a header; empty metrics are empty cells."""
    buffer = io.StringIO()
    fields = [
        "method",
        "label",
        "scale_aware",
        "median_scaled",
        "drop_rate",
        "region",
        "frames",
        *METRIC_NAMES,
    ]
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        record = row.to_dict()
        writer.writerow({k: _csv_value(record[k]) for k in fields})
    return buffer.getvalue()


def _csv_value(value: Any) -> str:
    """Return a CSV cell: empty for None, the shortest exact form for a float."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)
