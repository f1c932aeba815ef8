"""KITTI raw frames as the depth chapters read them: a split file -> snippet index -> resized frames.

Works the same on the real KITTI raw and on the synthetic one (same layout). Each camera of the
stereo rig is its own sequence, named ``<drive folder>/image_0<cam>``, so a split line's
``l``/``r`` selects the sequence.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from depthcast.data.formats import kitti_raw
from depthcast.data.sequences import SnippetSpec, build_index
from depthcast.geometry import scale_intrinsics

TRAIN_SPLIT = "splits/eigen_zhou/train_files.txt"
TEST_SPLIT = "splits/eigen/test_files.txt"


def sequence_name(folder: str, cam: int) -> str:
    return f"{folder}/image_{cam:02d}"


def parse_sequence(name: str) -> tuple[str, int]:
    folder, _, cam = name.rpartition("/image_")
    return folder, int(cam)


def resize_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Area-averaged resize (the pixel-centre convention of :func:`~depthcast.geometry.scale_intrinsics`)."""
    if image.shape[:2] == (height, width):
        return image
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


class KittiFrames:
    """``load(sequence, frame)`` -> ``{"image": (H, W, 3) uint8, "K": (3, 3)}`` at the network size.

    Picklable (DataLoader workers); drive readers are opened lazily and cached per process.
    """

    def __init__(self, root: str | Path, height: int, width: int):
        self.root, self.height, self.width = Path(root), int(height), int(width)
        self._drives: dict[str, kitti_raw.KittiRawDrive] = {}
        self._K: dict[tuple[str, int, tuple[int, int]], np.ndarray] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {"root": self.root, "height": self.height, "width": self.width, "_drives": {}, "_K": {}}

    def drive(self, folder: str) -> kitti_raw.KittiRawDrive:
        if folder not in self._drives:
            self._drives[folder] = kitti_raw.KittiRawDrive.from_folder(self.root, folder)
        return self._drives[folder]

    def frames(self, sequence: str) -> list[int]:
        folder, cam = parse_sequence(sequence)
        return self.drive(folder).frame_ids(cam)

    def intrinsics(self, folder: str, cam: int, native: tuple[int, int]) -> np.ndarray:
        key = (folder, cam, native)
        if key not in self._K:
            K = torch.from_numpy(self.drive(folder).K(cam)).double()
            K = scale_intrinsics(K, self.width / native[1], self.height / native[0])
            self._K[key] = K.float().numpy()
        return self._K[key]

    def __call__(self, sequence: str, frame: int) -> dict[str, Any]:
        folder, cam = parse_sequence(sequence)
        image = self.drive(folder).image(frame, cam)
        K = self.intrinsics(folder, cam, image.shape[:2])
        return {"image": resize_image(image, self.height, self.width), "K": K}

    def stereo(self, sequence: str, frame: int) -> dict[str, Any]:
        """The frame from the rig's other colour camera (2 <-> 3) at the network size, and the known
        ``T_source_target`` (4x4 float32): this camera's points in the other's frame. The rig is
        rectified, so it is a translation by the cameras' offset difference (``P_rect``: for a
        left target, ``(-baseline, 0, 0)``)."""
        folder, cam = parse_sequence(sequence)
        other = {2: 3, 3: 2}.get(cam)
        if other is None:
            raise ValueError(f"{sequence}: stereo sources need a colour camera (2 or 3), got camera {cam}")
        drive = self.drive(folder)
        T = np.eye(4, dtype=np.float64)
        T[:3, 3] = drive.calib.offset(other) - drive.calib.offset(cam)
        return {"image": resize_image(drive.image(frame, other), self.height, self.width),
                "T_source_target": T.astype(np.float32)}


def split_index(frames: KittiFrames, split: str, spec: SnippetSpec) -> list[tuple[str, int]]:
    """Snippet index of a split file (relative to the KITTI root): entries without the spec's context drop out."""
    entries = kitti_raw.read_split(frames.root / split, frames.root)
    candidates: dict[str, list[int]] = {}
    for e in entries:
        candidates.setdefault(sequence_name(e.folder, e.cam), []).append(e.frame)
    sequences = {name: frames.frames(name) for name in candidates}
    return build_index(sequences, spec, candidates)
