"""Reference predictors that need no training (thesis tab:depth-accuracy's non-learnt rows).

A reference is two functions, registered in :data:`REFERENCES`:

- ``fit(params) -> dict``: whatever it needs from the data (statistics of the training split),
  JSON-able; ``python -m depthcast reference NAME`` writes it, with its provenance (dataset root,
  GT kind, protocol), to ``runs/references/NAME.json`` (a DVC stage output);
- ``build(stats, params) -> DepthModel``: the predictor, evaluated like any trained family by
  ``python -m depthcast evaluate --family NAME --run-dir runs/references`` (its loader,
  ``load_NAME(run_dir, params)``, is listed in :data:`depthcast.models.registry.FAMILIES`).

``train_mean`` ("LiDAR Train set mean"): a constant map, the mean of every valid GT depth of the
training split (Zhou's list, both cameras), pooled over points, under the evaluation's GT kind,
valid range and crop. It is metric, so it is evaluated without median scaling (with it, any
constant would give the same scores).

``copy_last_scan`` ("Copy last LiDAR scan", thesis ch5, after Qi et al. 2019): the forecast of
frame ``t + n`` is the LiDAR scan of the last observed frame ``t`` (the evaluated test frame)
projected into the camera as it was then, copied unchanged; pixels without a point take the
nearest point's depth (the evaluation needs a positive depth at every GT point). Metric, no
median scaling. Its horizon is the evaluation's target offset (``evaluate --target-offset n``:
scored against the GT of ``t + n``); its ``predict(frames, *, entries)`` takes the batch's split
entries (the evaluation passes them to a ``predict`` with that keyword).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage
from tqdm import tqdm

from depthcast.data.formats import kitti_raw
from depthcast.data.formats.common import DatasetFormatError, require_file
from depthcast.errors import UserError
from depthcast.evaluation.kitti_gt import TRAIN_SPLIT, Drives, ground_truth
from depthcast.io import atomic_write_json
from depthcast.layout import REFERENCE_RUNS
from depthcast.metrics.depth import crop_mask
from depthcast.models.registry import DepthModel

REFERENCE_DIR = REFERENCE_RUNS


@dataclass(frozen=True)
class Reference:
    fit: Callable[..., dict]
    build: Callable[[dict, object], DepthModel]


def provenance(params) -> dict:
    """What a fitted reference depends on: it is stale when any of these differ."""
    e = params.eval
    return {"kitti_root": str(params.data.root("kitti")), "gt": e.gt, "min_depth": e.min_depth,
            "max_depth": e.max_depth, "crop": e.crop}


# --------------------------------------------------------------------------------- train-set mean

def fit_train_mean(params, progress: bool = True) -> dict:
    """Mean valid GT depth of the training split, pooled over all points of all its entries."""
    root = params.data.root("kitti")
    entries = kitti_raw.read_split(require_file(root / TRAIN_SPLIT, "training split (monodepth2 layout)"), root)
    if not entries:
        raise DatasetFormatError(f"{root / TRAIN_SPLIT}: the training split is empty")
    e = params.eval
    drives = Drives(root)
    total, count = 0.0, 0
    for entry in tqdm(entries, desc="train_mean", unit="img", disable=not progress):
        gt = ground_truth(drives(entry.folder), entry.frame, entry.cam, e.gt).astype(np.float64)
        valid = (gt > e.min_depth) & (gt < e.max_depth) & crop_mask(*gt.shape, e.crop).numpy()
        total += float(gt[valid].sum())
        count += int(valid.sum())
    if count == 0:
        raise DatasetFormatError(f"{root / TRAIN_SPLIT}: no valid {e.gt} ground-truth point in the training split")
    return {"mean_depth": total / count, "n_points": count, "n_images": len(entries)}


def build_train_mean(stats: dict, params) -> DepthModel:
    mean = float(stats["mean_depth"])

    def predict(frames: torch.Tensor) -> torch.Tensor:
        b, _, _, h, w = frames.shape
        return torch.full((b, 1, h, w), mean, dtype=torch.float32, device=frames.device)

    return DepthModel(family="train_mean", predict=predict, input_offsets=(0,), median_scaling=False)


# ------------------------------------------------------------------------------ copy last scan

KITTI_FPS = 10  # KITTI raw (and its synthetic stand-in) record at 10 Hz


def fill_nearest(sparse: np.ndarray) -> np.ndarray:
    """(H, W) depth with 0 = no point -> every pixel takes the depth of its nearest point."""
    empty = sparse <= 0
    if empty.all():
        raise DatasetFormatError("the past LiDAR scan has no point in the image")
    _, (rows, cols) = ndimage.distance_transform_edt(empty, return_indices=True)
    return sparse[rows, cols]


def fit_copy_last_scan(params, progress: bool = True) -> dict:
    return {}  # nothing to fit: it reads the test frame's own scan


def build_copy_last_scan(stats: dict, params) -> DepthModel:
    drives = Drives(params.data.root("kitti"))

    def predict(frames: torch.Tensor, *, entries) -> torch.Tensor:
        maps = [fill_nearest(ground_truth(drives(e.folder), e.frame, e.cam, "lidar")) for e in entries]
        return torch.from_numpy(np.stack(maps)).float()[:, None]

    return DepthModel(family="copy_last_scan", predict=predict, input_offsets=(0,), median_scaling=False)


REFERENCES: dict[str, Reference] = {
    "train_mean": Reference(fit_train_mean, build_train_mean),
    "copy_last_scan": Reference(fit_copy_last_scan, build_copy_last_scan),
}


# ------------------------------------------------------------------------------------ fit / load

def _reference(name: str) -> Reference:
    if name not in REFERENCES:
        raise UserError(f"unknown reference {name!r}; known: {', '.join(sorted(REFERENCES))}")
    return REFERENCES[name]


def reference_path(name: str, run_dir: str | Path = REFERENCE_DIR) -> Path:
    return Path(run_dir) / f"{name}.json"


def fit_reference(name: str, params, run_dir: str | Path = REFERENCE_DIR, progress: bool = True) -> Path:
    """Fit reference ``name`` on the training data of ``params``; write ``run_dir/name.json``."""
    stats = _reference(name).fit(params, progress=progress)
    return atomic_write_json(reference_path(name, run_dir), {"reference": name, **provenance(params), **stats})


def load_reference(name: str, run_dir: str | Path, params) -> DepthModel:
    """The predictor of a fitted reference; a file fitted under other params is refused."""
    ref = _reference(name)
    path = require_file(reference_path(name, run_dir), f"fitted reference (run `python -m depthcast reference {name}`)")
    try:
        stats = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetFormatError(f"{path}: unreadable reference file ({err.__class__.__name__})") from None
    stale = {k: (stats.get(k), v) for k, v in provenance(params).items() if stats.get(k) != v}
    if stale:
        k, (had, want) = next(iter(stale.items()))
        raise UserError(f"{path}: fitted with {k}={had!r} but params say {want!r}; "
                        f"rerun `python -m depthcast reference {name}`")
    return ref.build(stats, params)


def load_train_mean(run_dir: str | Path, params) -> DepthModel:
    """Family ``train_mean`` of :data:`depthcast.models.registry.FAMILIES`."""
    return load_reference("train_mean", run_dir, params)


def load_train_mean_scaled(run_dir: str | Path, params) -> DepthModel:
    """Family ``train_mean_scaled``: the same constant map, median-scaled per image as a monocular
    model is. The scale turns it into each image's GT median, so this is the floor that a
    median-scaled monocular network has to beat (no image structure at all)."""
    model = load_train_mean(run_dir, params)
    return DepthModel(family="train_mean_scaled", predict=model.predict, input_offsets=model.input_offsets,
                      median_scaling=True)


def load_copy_last_scan(run_dir: str | Path, params) -> DepthModel:
    """Family ``copy_last_scan`` of :data:`depthcast.models.registry.FAMILIES`."""
    return load_reference("copy_last_scan", run_dir, params)
