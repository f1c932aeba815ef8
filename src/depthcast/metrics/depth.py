"""Depth metrics of thesis tab:depth_metrics and the KITTI evaluation protocol of DESIGN §5.

Each metric is one function over the *valid* ground-truth depths ``gt`` and predictions ``pred``
(1-D tensors of equal length, metres). Its docstring's ``Formula:`` line is what the rendered
tab:depth_metrics shows, so the table cannot drift from the code.

Protocol (:func:`evaluate_image`): GT valid where ``min_depth < gt < max_depth``, inside the
Garg (or Eigen) crop; monocular predictions are median-scaled per image,
``s = median(gt) / median(pred)`` over the valid points; the scaled prediction is clamped to
``[min_depth, max_depth]``; metrics are computed per image and then averaged over images.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from depthcast.errors import UserError

Tensor = torch.Tensor


class EvaluationError(UserError, ValueError):
    """Inputs that cannot be scored under the protocol (no valid GT point, a bad prediction)."""

# Crops as fractions of (H, W): rows [top, bottom), cols [left, right).
# Garg et al. 2016 (the one the community uses with the Eigen split) and Eigen et al. 2014.
CROPS: dict[str, tuple[float, float, float, float]] = {
    "garg": (0.40810811, 0.99189189, 0.03594771, 0.96405229),
    "eigen": (0.3324324, 0.91351351, 0.0359477, 0.96405229),
}


def abs_rel(gt: Tensor, pred: Tensor) -> Tensor:
    """Absolute relative difference.

    Formula: $\\frac{1}{N}\\sum_i \\frac{|d_i - \\hat d_i|}{d_i}$
    Range: $[0, \\infty)$, lower is better.
    """
    return ((gt - pred).abs() / gt).mean()


def sq_rel(gt: Tensor, pred: Tensor) -> Tensor:
    """Squared relative difference (the thesis's table prints the square root by mistake).

    Formula: $\\frac{1}{N}\\sum_i \\frac{(d_i - \\hat d_i)^2}{d_i}$
    Range: $[0, \\infty)$, lower is better.
    """
    return ((gt - pred) ** 2 / gt).mean()


def rmse(gt: Tensor, pred: Tensor) -> Tensor:
    """Root mean squared error, in metres.

    Formula: $\\sqrt{\\frac{1}{N}\\sum_i (d_i - \\hat d_i)^2}$
    Range: $[0, \\infty)$, lower is better.
    """
    return ((gt - pred) ** 2).mean().sqrt()


def rmse_log(gt: Tensor, pred: Tensor) -> Tensor:
    """Root mean squared error of natural-log depths.

    Formula: $\\sqrt{\\frac{1}{N}\\sum_i (\\log d_i - \\log \\hat d_i)^2}$
    Range: $[0, \\infty)$, lower is better.
    """
    return ((gt.log() - pred.log()) ** 2).mean().sqrt()


def delta_accuracy(gt: Tensor, pred: Tensor, power: int) -> Tensor:
    """Share of points within a factor 1.25^k of the GT.

    ``k`` is ``power`` (1, 2, 3 for the three reported thresholds).

    Formula: $\\frac{1}{N}\\sum_i \\mathbb{I}\\left[\\max(\\frac{d_i}{\\hat d_i}, \\frac{\\hat d_i}{d_i}) < 1.25^k\\right]$
    Range: $[0, 1]$, higher is better.
    """
    ratio = torch.maximum(gt / pred, pred / gt)
    return (ratio < 1.25**power).to(gt.dtype).mean()


@dataclass(frozen=True)
class Metric:
    name: str  # column name in every result file
    label: str  # as the thesis's tables print it (LaTeX math where needed)
    fn: Callable[[Tensor, Tensor], Tensor]
    lower_is_better: bool
    doc_source: Callable  # whose docstring carries the formula


def _delta(power: int) -> Callable[[Tensor, Tensor], Tensor]:
    return lambda gt, pred: delta_accuracy(gt, pred, power)


# The thesis's column order (tab:results, tab:depth-accuracy, tab:results-1 ...).
METRICS: tuple[Metric, ...] = (
    Metric("abs_rel", "Abs Rel", abs_rel, True, abs_rel),
    Metric("sq_rel", "Sq Rel", sq_rel, True, sq_rel),
    Metric("rmse", "RMSE", rmse, True, rmse),
    Metric("rmse_log", "RMSE log", rmse_log, True, rmse_log),
    Metric("a1", "$\\delta<1.25$", _delta(1), False, delta_accuracy),
    Metric("a2", "$\\delta<1.25^2$", _delta(2), False, delta_accuracy),
    Metric("a3", "$\\delta<1.25^3$", _delta(3), False, delta_accuracy),
)
METRIC_NAMES = tuple(m.name for m in METRICS)


def docstring_field(fn: Callable, field: str) -> str:
    """The ``Field: value`` line of ``fn``'s docstring (used to render tab:depth_metrics)."""
    for line in (fn.__doc__ or "").splitlines():
        line = line.strip()
        if line.startswith(field + ":"):
            return line[len(field) + 1 :].strip()
    raise KeyError(f"{fn.__name__} has no '{field}:' line in its docstring")


def compute_depth_errors(gt: Tensor, pred: Tensor) -> dict[str, float]:
    """All metrics of :data:`METRICS` over already-selected valid points (1-D tensors)."""
    if gt.shape != pred.shape or gt.ndim != 1:
        raise ValueError(f"gt and pred must be 1-D of equal length, got {tuple(gt.shape)} and {tuple(pred.shape)}")
    if gt.numel() == 0:
        raise EvaluationError("no valid ground-truth points to evaluate")
    gt = gt.double()
    pred = pred.double()
    return {m.name: float(m.fn(gt, pred)) for m in METRICS}


@dataclass(frozen=True)
class EvalProtocol:
    """DESIGN §5. Stereo-trained models are evaluated with ``median_scaling=False``."""

    min_depth: float = 1e-3
    max_depth: float = 80.0
    crop: str = "garg"  # "garg" | "eigen" | "none"
    median_scaling: bool = True

    @classmethod
    def from_config(cls, cfg) -> "EvalProtocol":
        return cls(cfg.min_depth, cfg.max_depth, cfg.crop, cfg.median_scaling)


def crop_mask(height: int, width: int, crop: str, device=None) -> Tensor:
    """Boolean (H, W) mask of the evaluation crop (all True for ``"none"``). Do not modify it:
    it is cached per (size, crop, device)."""
    return _crop_mask(height, width, crop, None if device is None else str(device))


@functools.lru_cache(maxsize=16)
def _crop_mask(height: int, width: int, crop: str, device: str | None) -> Tensor:
    if crop == "none":
        return torch.ones(height, width, dtype=torch.bool, device=device)
    if crop not in CROPS:
        raise ValueError(f"unknown crop {crop!r}; choose one of {', '.join([*CROPS, 'none'])}")
    top, bottom, left, right = CROPS[crop]
    mask = torch.zeros(height, width, dtype=torch.bool, device=device)
    mask[int(top * height) : int(bottom * height), int(left * width) : int(right * width)] = True
    return mask


def median(x: Tensor) -> Tensor:
    """Median with the mean of the two middle values for even counts, as ``np.median`` (the
    KITTI evaluation code's convention); ``torch.median`` would return the lower one."""
    return torch.quantile(x, 0.5)


def _as_tensor(x) -> Tensor:
    return x if isinstance(x, Tensor) else torch.from_numpy(np.asarray(x))


def evaluate_image(
    gt,
    pred,
    protocol: EvalProtocol = EvalProtocol(),
    subsets: Mapping[str, Tensor] | None = None,
) -> dict[str, dict[str, float]]:
    """Metrics of one image under ``protocol``.

    ``gt``: (H, W) GT depth, 0 (or anything outside the valid range) = no measurement.
    ``pred``: (H, W) predicted depth, same resolution (resize before calling).
    ``subsets``: optional named (H, W) boolean masks (e.g. ``{"dynamic": m, "static": ~m}``);
    the median scale is always computed over *all* valid points, then each subset is scored.

    Returns ``{"all": metrics, <subset>: metrics | {} when the subset has no valid point,
    "_info": {"scale": s, "n_valid": n}}``.
    """
    gt, pred = _as_tensor(gt), _as_tensor(pred)
    if gt.shape != pred.shape or gt.ndim != 2:
        raise ValueError(f"gt and pred must both be (H, W), got {tuple(gt.shape)} and {tuple(pred.shape)}")
    valid = (gt > protocol.min_depth) & (gt < protocol.max_depth)
    valid &= crop_mask(*gt.shape, protocol.crop, device=gt.device)
    # Only the valid points are touched from here on (about 5 % of a KITTI image).
    gt_v, pred_v = gt[valid].double(), pred[valid].double()
    if gt_v.numel() == 0:
        raise EvaluationError("no valid ground-truth points in this image under the evaluation protocol")
    if not torch.isfinite(pred_v).all():
        raise EvaluationError("the prediction has NaN or infinite depths at valid ground-truth points")
    scale = 1.0
    if protocol.median_scaling:
        pred_median = median(pred_v)
        if pred_median <= 0:
            raise EvaluationError(f"median predicted depth is {float(pred_median):.3g}: cannot median-scale")
        scale = float(median(gt_v) / pred_median)
    pred_v = (pred_v * scale).clamp(protocol.min_depth, protocol.max_depth)
    out = {"all": compute_depth_errors(gt_v, pred_v)}
    for name, mask in (subsets or {}).items():
        sel = _as_tensor(mask).bool()[valid]
        out[name] = compute_depth_errors(gt_v[sel], pred_v[sel]) if sel.any() else {}
    out["_info"] = {"scale": scale, "n_valid": int(valid.sum())}
    return out


def evaluate_images(
    gts: Sequence, preds: Sequence, protocol: EvalProtocol = EvalProtocol()
) -> tuple[list[dict[str, float]], dict[str, float]]:
    """Per-image metrics (for paired bootstraps) and their per-image average (the reported row)."""
    if len(gts) != len(preds):
        raise ValueError(f"{len(gts)} ground-truth maps but {len(preds)} predictions")
    per_image = [evaluate_image(g, p, protocol)["all"] for g, p in zip(gts, preds)]
    mean = {k: float(np.mean([r[k] for r in per_image])) for k in METRIC_NAMES}
    return per_image, mean
