"""Chapter 4: train and score the frozen instance segmenter (Mask R-CNN) on the synthetic KITTI labels.

The stand-in for the thesis's Cityscapes-pretrained EfficientPS (:mod:`depthcast.models.instance_segmenter`).
Training frames: the left images of the Eigen-Zhou training split (only cam 2 has instance
labels); scored on the left images of the Eigen test split. Labels come from the renderer's
``synth_gt``: an instance is a track id (``instanceId % 1000``; a cyclist's rider and bicycle
pixels share one), its class from ``objects.csv`` mapped by ``class_map``; instances smaller than
``min_area`` pixels at the network size are dropped (from training targets and from scoring).

:func:`train` is CLI-independent: ``train(section, out_dir)`` with ``section`` a mapping (or a
pydantic section) laid out as :class:`SegmenterStageConfig`. It writes ``model.safetensors``,
``train_metrics.json`` (by the shared loop) and ``mask_quality.json``; its wall time is the stage's
(``depthcast.stage_times``), kept out of the run folder so that the folder's hash is reproducible.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset
from tqdm import tqdm

from depthcast import layout
from depthcast.data.formats import kitti_raw, synth_gt
from depthcast.data.kitti_frames import TEST_SPLIT, TRAIN_SPLIT, KittiFrames, sequence_name
from depthcast.io import atomic_write_json
from depthcast.models.instance_depth import mask_boxes
from depthcast.models.instance_segmenter import (CLASSES, DEFAULT_CLASS_MAP, SegmenterOptions, build_segmenter,
                                                 detection_loss, evaluate_masks, predict)

if TYPE_CHECKING:
    from depthcast.config import RuntimeConfig

RUNS = layout.run_dir("ch4_segmenter")
QUALITY_NAME = "mask_quality.json"


@dataclass(frozen=True)
class SegmenterStageConfig:
    """The params section the stage reads (suggested key ``ch4_segmenter``)."""

    kitti_root: str = "data/synth/kitti"
    height: int = 96
    width: int = 320
    model: SegmenterOptions = field(default_factory=SegmenterOptions)
    train: Mapping[str, Any] = field(default_factory=lambda: dict(
        batch_size=2, lr=1e-3, weight_decay=0.0, max_steps=300, checkpoint_every=100, log_every=10))
    class_map: Mapping[str, str] = field(default_factory=lambda: dict(DEFAULT_CLASS_MAP))
    min_area: int = 16                  # pixels at the network size
    flip: bool = True                   # horizontal flips, p = 0.5
    max_train_images: int | None = None  # evenly spaced subset of the training frames (None: all)
    max_eval_images: int | None = None
    score_threshold: float = 0.5        # of predict() and of PQ
    seed: int = 0

    @classmethod
    def from_section(cls, section: Any) -> "SegmenterStageConfig":
        v = dict(section.model_dump() if hasattr(section, "model_dump") else section)
        unknown = set(v) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"ch4 segmenter: unknown key(s) {', '.join(sorted(unknown))}")
        if isinstance(v.get("model"), Mapping):
            v["model"] = SegmenterOptions.from_mapping(v["model"])
        return cls(**v)


def decode_instances(instance_ids: np.ndarray, objects: Mapping[int, Mapping[str, Any]],
                     class_map: Mapping[str, str], classes: Sequence[str] = CLASSES,
                     size: tuple[int, int] | None = None, min_area: int = 1
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cityscapes instanceIds ``(H, W)`` -> ``(masks (n, h, w) bool, labels (n,) 1-based, tracks (n,))``.

    ``objects``: the frame's ``{track: {"class": ...}}`` of :func:`~depthcast.data.formats.synth_gt.read_objects`;
    tracks whose class is not in ``class_map`` are skipped. ``size`` (h, w): nearest resize of the
    id image first (the network size).
    """
    ids = np.asarray(instance_ids).astype(np.int64)
    if size is not None and ids.shape != tuple(size):
        ids = cv2.resize(ids.astype(np.int32), (size[1], size[0]), interpolation=cv2.INTER_NEAREST).astype(np.int64)
    track = np.where(ids >= 1000, ids % 1000, 0)
    masks, labels, tracks = [], [], []
    for t in np.unique(track[track > 0]).tolist():
        obj = objects.get(t)
        cls = class_map.get(obj["class"]) if obj is not None else None
        if cls is None or cls not in classes:
            continue
        m = track == t
        if m.sum() < min_area:
            continue
        masks.append(m)
        labels.append(classes.index(cls) + 1)
        tracks.append(t)
    h, w = track.shape
    return (np.stack(masks) if masks else np.zeros((0, h, w), bool), np.array(labels, np.int64),
            np.array(tracks, np.int64))


class InstanceFrames(Dataset):
    """Left frames of a KITTI split with their instance targets, in Mask R-CNN's format.

    ``dataset[i]`` -> ``(image (3, H, W) float [0, 1], {"boxes" (n, 4), "labels" (n,), "masks" (n, H, W) uint8})``.
    Flips (``flip=True``) are drawn per ``(seed, epoch, index)``, so a resumed run sees the same ones.
    """

    def __init__(self, root: str | Path, split: str, height: int, width: int, class_map: Mapping[str, str],
                 min_area: int = 16, flip: bool = False, max_images: int | None = None, seed: int = 0):
        self.frames = KittiFrames(root, height, width)
        seen, entries = set(), []
        for e in kitti_raw.read_split(Path(root) / split, root):
            if e.cam == 2 and (e.folder, e.frame) not in seen:  # instance labels exist for cam 2 only
                seen.add((e.folder, e.frame))
                entries.append((e.folder, e.frame))
        if max_images is not None and len(entries) > max_images:
            picks = np.linspace(0, len(entries) - 1, max_images).round().astype(int)
            entries = [entries[i] for i in picks]
        if not entries:
            raise ValueError(f"{Path(root) / split}: no left-camera frames")
        self.entries = entries
        self.class_map, self.min_area, self.flip, self.seed, self.epoch = dict(class_map), min_area, flip, seed, 0
        self.size = (height, width)
        self._objects: dict[str, dict] = {}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.entries)

    def _drive_objects(self, folder: str) -> dict:
        if folder not in self._objects:
            self._objects[folder] = synth_gt.read_objects(self.frames.drive(folder).path)
        return self._objects[folder]

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        folder, frame = self.entries[i]
        image = torch.from_numpy(self.frames(sequence_name(folder, 2), frame)["image"]).permute(2, 0, 1).float() / 255
        drive = self.frames.drive(folder).path
        if not synth_gt.has_synth_gt(drive):
            raise FileNotFoundError(f"{drive}: no synth_gt/ instance labels (the segmenter trains on synthetic KITTI)")
        objects = self._drive_objects(folder).get(frame, {})
        masks, labels, _ = decode_instances(synth_gt.read_instance(drive, frame), objects,
                                            self.class_map, size=self.size, min_area=self.min_area)
        masks_t = torch.from_numpy(masks)
        if self.flip:
            seed = int(np.random.SeedSequence([self.seed, self.epoch, i]).generate_state(1)[0])
            g = torch.Generator().manual_seed(seed)
            if torch.rand((), generator=g) < 0.5:
                image, masks_t = image.flip(-1), masks_t.flip(-1)
        return image, {"boxes": mask_boxes(masks_t), "labels": torch.from_numpy(labels),
                       "masks": masks_t.to(torch.uint8)}


def collate(batch: Sequence[tuple[torch.Tensor, dict]]) -> tuple[list[torch.Tensor], list[dict]]:
    images, targets = zip(*batch)
    return list(images), list(targets)


def loss_fn(model, batch):
    """For :func:`~depthcast.training.fit`: the summed Mask R-CNN losses of a collated batch."""
    images, targets = batch
    return detection_loss(model, images, targets)


def evaluate(model, dataset: InstanceFrames, score_threshold: float = 0.5, batch_size: int = 8,
             min_area: int | None = None) -> dict[str, Any]:
    """:func:`~depthcast.models.instance_segmenter.evaluate_masks` of ``model`` on ``dataset`` (no flips).

    Predicted masks smaller than ``min_area`` (default: the dataset's) are dropped, as the GT
    instances that small are: a detection of a dropped GT object would otherwise count as a
    false positive.
    """
    min_area = dataset.min_area if min_area is None else min_area
    preds, gts = [], []
    device = next(model.parameters()).device
    for k in tqdm(range(0, len(dataset), batch_size), desc="segmenter eval", unit="batch"):
        items = [dataset[j] for j in range(k, min(k + batch_size, len(dataset)))]
        out = predict(model, [im.to(device) for im, _ in items], score_threshold=0.0)
        for (_, t), p in zip(items, out):
            big = p["masks"].flatten(1).sum(1) >= min_area
            preds.append({key: v[big].cpu() for key, v in p.items()})
            gts.append({"masks": t["masks"].bool(), "labels": t["labels"]})
    quality = evaluate_masks(preds, gts, pq_score_threshold=score_threshold)
    quality["images"] = len(dataset)
    return quality


def _json_safe(x: Any) -> Any:
    """NaN (a class without GT / TPs) -> None: strict JSON has no NaN."""
    if isinstance(x, Mapping):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, float) and np.isnan(x):
        return None
    return x


def train(section: Any, runtime: RuntimeConfig, out_dir: str | Path = RUNS) -> dict[str, Any]:
    """Train the segmenter into ``out_dir`` and score it on the test split; returns the mask quality.

    ``section``: a mapping / pydantic section with :class:`SegmenterStageConfig`'s keys;
    ``runtime``: ``params.runtime``.
    """
    from depthcast.config import TrainConfig
    from depthcast.training import WEIGHTS_NAME, fit

    cfg = SegmenterStageConfig.from_section(section)
    out_dir = Path(out_dir)
    train_cfg = TrainConfig(**dict(cfg.train))
    torch.manual_seed(cfg.seed)
    model = build_segmenter(cfg.model, (cfg.height, cfg.width))
    dataset = InstanceFrames(cfg.kitti_root, TRAIN_SPLIT, cfg.height, cfg.width, cfg.class_map, cfg.min_area,
                             flip=cfg.flip, max_images=cfg.max_train_images, seed=cfg.seed)
    metrics = fit(model, loss_fn, dataset, train_cfg, out_dir, seed=cfg.seed, runtime=runtime, collate_fn=collate)
    model.eval()
    test = InstanceFrames(cfg.kitti_root, TEST_SPLIT, cfg.height, cfg.width, cfg.class_map, cfg.min_area,
                          max_images=cfg.max_eval_images)
    quality = evaluate(model, test, cfg.score_threshold)
    quality.update(train_images=len(dataset), steps=metrics["steps"], weights=str(out_dir / WEIGHTS_NAME))
    quality = _json_safe(quality)
    atomic_write_json(out_dir / QUALITY_NAME, quality)
    return quality


def load_segmenter(run_dir: str | Path, section: Any):
    """The trained segmenter of ``run_dir`` (``model.safetensors``), frozen and in eval mode."""
    from safetensors.torch import load_file

    from depthcast.training import WEIGHTS_NAME

    cfg = SegmenterStageConfig.from_section(section)
    path = Path(run_dir) / WEIGHTS_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no trained segmenter (run its training stage first)")
    model = build_segmenter(cfg.model, (cfg.height, cfg.width))
    model.load_state_dict(load_file(path))
    model.eval().requires_grad_(False)
    return model
