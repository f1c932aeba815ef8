"""KITTI raw ground truth as the depth evaluation and the references read it (real or synthetic).

``eval.gt`` picks the kind:

- ``lidar``: the frame's raw LiDAR scan projected into the camera (the Eigen protocol, the
  thesis's choice), exactly: each point at the pixel whose centre it is nearest, its depth the
  camera's z (:func:`~depthcast.data.formats.kitti_raw.project_velodyne`'s defaults). The
  synthetic default: there the scan lands on pixel centres and agrees with the dense depth.
- ``lidar_export``: the same scan as the field's published Eigen-split numbers score it (the
  ``gt_depths.npz`` of monodepth2's ``export_gt_depth.py``, which the thesis's reference rows
  use): the depth is the LiDAR's forward distance (velo x, about 0.27 m more than the camera's
  z on the KITTI rig) and every point moves one pixel up and left (its 1-based MATLAB heritage).
  The ``paper`` preset's default, so that rows measured on real KITTI compare with the reported
  ones.
- ``improved``: the dense improved GT of ``proj_depth/groundtruth`` (Uhrig et al. 2017; 652 of
  the 697 real Eigen test frames have one). The community scores it without the Garg crop; here
  the crop stays ``eval.crop`` (``garg`` in every preset): set ``eval.crop: none`` to match.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from depthcast.data.formats import kitti_raw
from depthcast.data.kitti_frames import TEST_SPLIT, TRAIN_SPLIT  # noqa: F401  (re-exported: one home)


def ground_truth(drive: kitti_raw.KittiRawDrive, frame: int, cam: int, kind: str) -> np.ndarray:
    """(H, W) float32 metres, 0 = no measurement: the projected LiDAR scan (two conventions) or the improved GT."""
    if kind == "lidar":
        return drive.lidar_depth(frame, cam)
    if kind == "lidar_export":
        return drive.lidar_depth(frame, cam, matlab_offset=True, depth="forward")
    if kind == "improved":
        return drive.depth_gt(frame, cam)
    raise ValueError(f"unknown ground-truth kind {kind!r}; choose lidar, lidar_export or improved")


class Drives:
    """Drive readers by split-file folder, opened once."""

    def __init__(self, root: Path):
        self.root, self._cache = Path(root), {}

    def __call__(self, folder: str) -> kitti_raw.KittiRawDrive:
        if folder not in self._cache:
            self._cache[folder] = kitti_raw.KittiRawDrive.from_folder(self.root, folder)
        return self._cache[folder]
