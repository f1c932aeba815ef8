"""Background chapter: the worked examples behind tab:depth_metrics.

Two examples, both computed by :mod:`depthcast.metrics.depth`:

* four hand-checkable points whose per-point terms the table prints next to the metric values;
* a KITTI-sized sparse LiDAR-like map (ground plane seen from 1.65 m, façades behind) with a
  prediction that is right up to noise and an unknown global scale, as a monocular network's
  is, scored with and without the per-image median scaling of the protocol.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from depthcast.config import BackgroundConfig, DepthEvalConfig
from depthcast.io import atomic_write_json
from depthcast.layout import metrics_path
from depthcast.metrics.depth import METRICS, EvalProtocol, compute_depth_errors, docstring_field, evaluate_image

OUT = metrics_path("background", "depth_metrics")

HAND_GT = [2.0, 4.0, 8.0, 10.0]
HAND_PRED = [1.0, 4.0, 10.0, 5.0]

CAMERA_HEIGHT = 1.65  # metres, KITTI's
MONOCULAR_SCALE = 1 / 3.2  # the unknown scale of a monocular prediction in the example


def sparse_example(cfg: BackgroundConfig) -> tuple[np.ndarray, np.ndarray]:
    """GT (0 = no LiDAR return) and prediction of the sparse example, (H, W) float32 each."""
    h, w = cfg.example_height, cfg.example_width
    rng = np.random.default_rng(cfg.seed)
    fy, cy = 1.92 * h, 0.5 * h  # KITTI-like normalised intrinsics (DESIGN §4)
    v = np.arange(h, dtype=np.float64)[:, None] + 0.5
    ground = np.where(v > cy, fy * CAMERA_HEIGHT / np.maximum(v - cy, 1e-6), np.inf)
    # façades: a set-back per column block, between 12 and 45 m
    blocks = rng.uniform(12, 45, size=w // 40 + 1)
    facade = np.repeat(blocks, 40)[:w][None, :]
    dense = np.minimum(ground, facade)
    # 64-beam-like sparsity: returns only in the lower part of the image, random per pixel
    lidar = (rng.random((h, w)) < cfg.lidar_density) & (v > 0.3 * h)
    gt = np.where(lidar, dense, 0.0)
    # a network's errors are spatially smooth: log-normal noise on 16×16-pixel cells
    cells = rng.normal(0.0, 0.12, size=(-(-h // 16), -(-w // 16)))
    noise = np.repeat(np.repeat(cells, 16, axis=0), 16, axis=1)[:h, :w]
    pred = dense * np.exp(noise) * MONOCULAR_SCALE
    return gt.astype(np.float32), pred.astype(np.float32)


def definitions() -> list[dict[str, str]]:
    """Metric name, label, formula and range, read from the metric functions' docstrings."""
    rows = []
    for m in METRICS:
        row = {
            "metric": m.name, "label": m.label, "formula": docstring_field(m.doc_source, "Formula"),
            "range": docstring_field(m.doc_source, "Range"),
            "description": m.doc_source.__doc__.strip().splitlines()[0],
        }
        if m.name in ("a1", "a2", "a3"):  # one docstring serves the three thresholds
            row["formula"] = row["formula"].replace("1.25^k", f"1.25^{m.name[1]}")
            row["description"] = row["description"].replace("1.25^k", f"1.25^{m.name[1]}")
        rows.append(row)
    return rows


def run(eval_cfg: DepthEvalConfig, cfg: BackgroundConfig, out: Path = OUT) -> dict:
    gt_t, pred_t = torch.tensor(HAND_GT), torch.tensor(HAND_PRED)
    hand = compute_depth_errors(gt_t, pred_t)
    # each metric on each point alone: AbsRel, SqRel and the δ's average to the values above;
    # the RMSEs are the root mean square of their column
    per_point = [compute_depth_errors(gt_t[i : i + 1], pred_t[i : i + 1]) for i in range(len(HAND_GT))]
    gt, pred = sparse_example(cfg)
    protocol = EvalProtocol.from_config(eval_cfg)
    scaled = evaluate_image(gt, pred, protocol)
    unscaled = evaluate_image(gt, pred, dataclasses.replace(protocol, median_scaling=False))
    result = {
        "definitions": definitions(),
        "protocol": eval_cfg.model_dump(),
        "hand_example": {"gt": HAND_GT, "pred": HAND_PRED, "metrics": hand, "per_point": per_point},
        "sparse_example": {
            "height": cfg.example_height, "width": cfg.example_width, "lidar_density": cfg.lidar_density,
            "seed": cfg.seed, "true_scale": 1 / MONOCULAR_SCALE,
            "n_valid": scaled["_info"]["n_valid"], "median_scale": scaled["_info"]["scale"],
            "median_scaled": scaled["all"], "unscaled": unscaled["all"],
        },
    }
    atomic_write_json(out, result)
    return result
