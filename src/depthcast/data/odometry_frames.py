"""KITTI odometry sequences as the depth chapters read them (thesis ch5 tab:pose: train on 00-08,
test on 09 / 10): the same frame-loader interface as :class:`~depthcast.data.kitti_frames.KittiFrames`
(``frames(sequence)``, ``loader(sequence, frame) -> {"image", "K"}``), so that
:class:`~depthcast.data.sequences.SnippetDataset` builds snippets from either. A sequence is
named by its two-digit number; camera 2 (left colour) is read. Works the same on the real
odometry benchmark and on the synthetic one (same layout).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from depthcast.data.formats import kitti_odometry
from depthcast.data.kitti_frames import resize_image
from depthcast.data.sequences import SnippetSpec, build_index
from depthcast.geometry import scale_intrinsics

CAMERA = 2


class OdometryFrames:
    """``load(sequence, frame)`` -> ``{"image": (H, W, 3) uint8, "K": (3, 3)}`` at the network size."""

    def __init__(self, root: str | Path, height: int, width: int):
        self.root, self.height, self.width = Path(root), int(height), int(width)
        self._sequences: dict[str, kitti_odometry.KittiOdometrySequence] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {"root": self.root, "height": self.height, "width": self.width, "_sequences": {}}

    def sequence(self, name: str | int) -> kitti_odometry.KittiOdometrySequence:
        name = kitti_odometry.sequence_name(name)
        if name not in self._sequences:
            self._sequences[name] = kitti_odometry.KittiOdometrySequence(self.root, name)
        return self._sequences[name]

    def frames(self, sequence: str) -> list[int]:
        return self.sequence(sequence).frame_ids(CAMERA)

    def __call__(self, sequence: str, frame: int) -> dict[str, Any]:
        seq = self.sequence(sequence)
        image = seq.image(frame, CAMERA)
        K = scale_intrinsics(torch.from_numpy(seq.K(CAMERA)).double(), self.width / image.shape[1],
                             self.height / image.shape[0])
        return {"image": resize_image(image, self.height, self.width), "K": K.float().numpy()}

    def camera_poses(self, sequence: str) -> np.ndarray:
        """``(N, 4, 4)`` ground-truth ``T_cam(0)_cam(i)`` of the read camera (``poses/NN.txt``)."""
        seq = self.sequence(sequence)
        if not seq.has_poses():
            raise FileNotFoundError(f"{kitti_odometry.poses_path(self.root, seq.seq)}: no ground-truth poses for "
                                    f"sequence {seq.seq} (the benchmark has them for 00-10 only)")
        return seq.poses_cam(CAMERA)


def odometry_index(frames: OdometryFrames, sequences: Iterable[int], spec: SnippetSpec) -> list[tuple[str, int]]:
    """Snippet index over whole sequences: every frame with the spec's frames around it."""
    names = [kitti_odometry.sequence_name(s) for s in sequences]
    return build_index({name: frames.frames(name) for name in names}, spec)
