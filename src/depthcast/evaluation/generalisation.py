"""Depth inference off the training distribution: the shifted test sets of the generalisation study.

Thesis ch6 sec:generalization: models trained on KITTI are scored, without retraining, on

- :class:`CityscapesSet`: the domain gap. Another city and rig (the Cityscapes stand-in); the GT is
  the depth of the dataset's disparity maps, ``baseline * fx / d`` (SGM disparity in the real
  dataset), no crop;
- :class:`KittiIntrinsicsSet`: the camera parameters. The KITTI test split with its frames and GT
  unchanged, but every model is told ``f = focal_px`` pixels (thesis f = 1) and the principal point
  at the image centre; a model that does not read K scores as on KITTI, one that builds a cost
  volume from K does not. Garg crop, as on KITTI;
- :class:`RobotCarSet`: weather. One RobotCar traversal of a condition (overcast, rain, snow); the GT
  is its projected LiDAR-like depth, no crop.

A set yields :class:`Sample` s: the frames at the model's ``input_offsets`` resized to the network
input (:func:`~depthcast.data.kitti_frames.resize_image`), the ``(3, 3)`` intrinsics the model is
told at that size, and the GT. Every model of a comparison scores the same samples: ``history``
(the longest context of the compared models) sets which frames have enough past frames.

:func:`score_set` runs a :class:`~depthcast.models.registry.DepthModel` over a set with the KITTI
protocol (:func:`depthcast.evaluation.depth.score_image`: median scaling per image, clamping); a
``predict`` that takes ``entries`` receives the batch's samples (``sample.K`` for a cost volume).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import islice
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch

from depthcast.data.formats import cityscapes, robotcar
from depthcast.data.kitti_frames import resize_image
from depthcast.errors import UserError
from depthcast.evaluation.depth import (
    ImageScore,
    _accepts_entries,
    _check_prediction,
    item_id,
    prediction_to_gt_size,
    read_test_split,
    score_image,
)
from depthcast.evaluation.kitti_gt import Drives, ground_truth
from depthcast.geometry.camera import kitti_normalised_intrinsics, scale_intrinsics
from depthcast.metrics.depth import EvalProtocol, EvaluationError


@dataclass(frozen=True)
class Sample:
    """One scored image: ``frames`` (k, 3, H, W) float32 in [0, 1] oldest first, ``K`` (3, 3) at
    H x W, ``gt`` (h, w) metres (0 = none); ``item`` names it in the per-image files."""

    item: str
    frames: np.ndarray
    K: torch.Tensor
    gt: np.ndarray


def _stack(images: Sequence[np.ndarray], height: int, width: int) -> np.ndarray:
    return np.stack([resize_image(im, height, width) for im in images]).transpose(0, 3, 1, 2).astype(np.float32) / 255.0


class ShiftedSet:
    """A test set off the training distribution; subclasses give the samples."""

    name: str
    crop: str = "none"

    def samples(self, offsets: Sequence[int], height: int, width: int) -> Iterator[Sample]:
        raise NotImplementedError

    def __len__(self) -> int:
        raise NotImplementedError


def _check_offsets(offsets: Sequence[int], history: int, where: str) -> None:
    if max(offsets) > 0 or -min(offsets) > history:
        raise UserError(f"{where}: a model's input offsets {tuple(offsets)} reach outside the {history} past frames "
                        f"this set was built for (and no future frame is used)")


class CityscapesSet(ShiftedSet):
    """The annotated frames of a Cityscapes split, their past frames from ``leftImg8bit_sequence``."""

    def __init__(self, root: str | Path, split: str, history: int):
        self.name, self.history = "cityscapes", int(history)
        self.reader = cityscapes.CityscapesReader(root, split)
        if len(self.reader) == 0:
            raise UserError(f"{root}: the Cityscapes {split} split is empty")

    def __len__(self) -> int:
        return len(self.reader)

    def samples(self, offsets, height, width):
        _check_offsets(offsets, self.history, f"Cityscapes {self.reader.split}")
        for i in range(len(self.reader)):
            frames = [self.reader.sequence_frame(i, o) if o else self.reader.image(i) for o in offsets]
            native = frames[-1].shape[:2]
            c = self.reader.camera(i)["intrinsic"]
            K = torch.tensor([[c["fx"], 0.0, c["u0"]], [0.0, c["fy"], c["v0"]], [0.0, 0.0, 1.0]], dtype=torch.float64)
            K = scale_intrinsics(K, width / native[1], height / native[0]).float()
            yield Sample(f"cityscapes/{self.reader.split}/{self.reader.samples[i].stem}", _stack(frames, height, width),
                         K, self.reader.depth(i))


class KittiIntrinsicsSet(ShiftedSet):
    """The KITTI test split, every model told ``f = focal_px`` and a centred principal point;
    ``focal_px=None``: the drives' own intrinsics (the unshifted reference)."""

    crop = "garg"

    def __init__(self, root: str | Path, gt: str, focal_px: float | None, history: int):
        self.root, self.gt, self.focal, self.history = Path(root), gt, focal_px, int(history)
        self.name = "kitti" if focal_px is None else f"kitti_f{focal_px:g}"
        self.entries = read_test_split(self.root)
        self.drives = Drives(self.root)

    def __len__(self) -> int:
        return len(self.entries)

    def intrinsics(self, drive, cam: int, native: tuple[int, int], height: int, width: int) -> torch.Tensor:
        if self.focal is None:
            K = torch.from_numpy(drive.K(cam)).double()
            return scale_intrinsics(K, width / native[1], height / native[0]).float()
        return kitti_normalised_intrinsics(height, width, self.focal / width, self.focal / height, 0.5, 0.5)

    def samples(self, offsets, height, width):
        _check_offsets(offsets, self.history, "KITTI test split")
        for e in self.entries:
            drive = self.drives(e.folder)
            frames = [drive.image(e.frame + o, e.cam) for o in offsets]
            K = self.intrinsics(drive, e.cam, frames[-1].shape[:2], height, width)
            yield Sample(item_id(e), _stack(frames, height, width), K, ground_truth(drive, e.frame, e.cam, self.gt))


def weather_traversal(root: str | Path, condition: str) -> robotcar.RobotCarTraversal:
    """The one traversal under ``root`` whose ``condition.txt`` says ``condition``."""
    root = Path(root)
    found = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []:
        if (folder / "stereo.timestamps").is_file():
            traversal = robotcar.RobotCarTraversal(folder)
            if traversal.condition == condition:
                found.append(traversal)
    if len(found) != 1:
        raise UserError(f"{root}: expected one RobotCar traversal whose condition.txt says {condition!r}, "
                        f"found {len(found)}")
    return found[0]


class RobotCarSet(ShiftedSet):
    """Every frame of a traversal that has ``history`` frames before it. ``intrinsics``: the camera's
    normalised fx/W, fy/H, cx/W, cy/H (RobotCar keeps its camera models apart from the images)."""

    def __init__(self, root: str | Path, condition: str, intrinsics: Sequence[float], history: int):
        self.name, self.history = f"robotcar_{condition}", int(history)
        self.traversal = weather_traversal(root, condition)
        self.normalised = tuple(float(v) for v in intrinsics)
        self.stamps = self.traversal.timestamps()
        if len(self.stamps) <= self.history:
            raise UserError(f"{self.traversal.root}: {len(self.stamps)} frames, too few for {self.history} past frames")

    def __len__(self) -> int:
        return len(self.stamps) - self.history

    def samples(self, offsets, height, width):
        _check_offsets(offsets, self.history, str(self.traversal.root))
        K = kitti_normalised_intrinsics(height, width, *self.normalised)
        for j in range(self.history, len(self.stamps)):
            frames = [self.traversal.image(self.stamps[j + o]) for o in offsets]
            yield Sample(f"robotcar/{self.traversal.name}/{self.stamps[j]}", _stack(frames, height, width), K,
                         self.traversal.depth(self.stamps[j]))


def score_set(model, shifted: ShiftedSet, protocol: EvalProtocol, height: int, width: int, device,
              batch_size: int = 8, progress=None) -> list[ImageScore]:
    """Per-image scores of ``model`` (a :class:`~depthcast.models.registry.DepthModel`) on ``shifted``
    under ``protocol`` with the set's crop; ``progress(n)`` is told each batch's size."""
    protocol = replace(protocol, crop=shifted.crop, median_scaling=protocol.median_scaling and model.median_scaling)
    pass_entries = _accepts_entries(model.predict)
    scores: list[ImageScore] = []
    samples = shifted.samples(tuple(model.input_offsets), height, width)
    while batch := list(islice(samples, batch_size)):
        frames = torch.from_numpy(np.stack([s.frames for s in batch])).to(device)
        with torch.inference_mode():
            out = model.predict(frames, entries=batch) if pass_entries else model.predict(frames)
        for s, d in zip(batch, _check_prediction(out, len(batch), model.family)[:, 0]):
            gt = torch.from_numpy(np.asarray(s.gt, dtype=np.float32))
            try:
                score = score_image(gt, prediction_to_gt_size(d, tuple(gt.shape)), protocol)
            except EvaluationError as err:
                raise EvaluationError(f"{s.item}: {err}") from None
            score.item = s.item
            scores.append(score)
        if progress is not None:
            progress(len(batch))
    if not scores:
        raise EvaluationError(f"{shifted.name}: no sample to score")
    return scores
