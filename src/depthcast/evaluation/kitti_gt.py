"""KITTI raw ground truth as the depth evaluation and the references read it (real or synthetic).

``eval.gt`` picks the kind: ``lidar`` = the frame's raw LiDAR scan projected into the camera
(the Eigen protocol, the thesis's choice), ``improved`` = the dense improved GT of
``proj_depth/groundtruth`` (Uhrig et al. 2017; 652 of the 697 real Eigen test frames have one).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from depthcast.data.formats import kitti_raw
from depthcast.data.kitti_frames import TEST_SPLIT, TRAIN_SPLIT  # noqa: F401  (re-exported: one home)


def ground_truth(drive: kitti_raw.KittiRawDrive, frame: int, cam: int, kind: str) -> np.ndarray:
    """(H, W) float32 metres, 0 = no measurement: the projected LiDAR scan or the improved GT."""
    if kind == "lidar":
        return drive.lidar_depth(frame, cam)
    if kind == "improved":
        return drive.depth_gt(frame, cam)
    raise ValueError(f"unknown ground-truth kind {kind!r}; choose lidar or improved")


class Drives:
    """Drive readers by split-file folder, opened once."""

    def __init__(self, root: Path):
        self.root, self._cache = Path(root), {}

    def __call__(self, folder: str) -> kitti_raw.KittiRawDrive:
        if folder not in self._cache:
            self._cache[folder] = kitti_raw.KittiRawDrive.from_folder(self.root, folder)
        return self._cache[folder]
