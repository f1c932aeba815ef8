"""The walk over the test split that chapter 4's instance evaluations share.

Both the object-motion scores (:mod:`.object_poses`) and the diagnosis probes
(:mod:`.instance_diagnosis`) look at the left test images that have the synthetic world's ground
truth and both neighbours, as snippets ``(t-1, t, t+1)`` at the network size with the renderer's
instances, and at every (target instance, source) pair whose object the renderer knows in both
frames, with its true motion. This module is that walk, once.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from depthcast.data.formats import synth_gt
from depthcast.data.formats.kitti_raw import SplitEntry
from depthcast.data.kitti_frames import sequence_name
from depthcast.data.formats.cityscapes import INSTANCE_ID_BASE
from depthcast.depthkit.instances import Instances, instances_from_ids
from depthcast.errors import UserError
from depthcast.evaluation.depth import Drives, read_test_split
from depthcast.experiments import ch4_instance as ci

#: the chapter-4 sources of the target, in the order of the models' pose outputs
OFFSETS = (-1, 1)
BATCH = 8


def true_object_motion(T_wc_s: np.ndarray, T_wo_t: np.ndarray, T_wo_s: np.ndarray) -> np.ndarray:
    """``T_o = T_wc(s)^-1 T_wo(s) T_wo(t)^-1 T_wc(s)``: the object's motion from t to s, acting on
    points in the source camera frame (the frame of the models' instance poses)."""
    return np.linalg.inv(T_wc_s) @ T_wo_s @ np.linalg.inv(T_wo_t) @ T_wc_s


@dataclass(frozen=True)
class SnippetBatch:
    """Up to :data:`BATCH` test snippets: ``images`` ``(B, 3, 3, H, W)`` in [0, 1] (t-1, t, t+1),
    ``K`` ``(B, 3, 3)``, ``ids`` ``(B, 3, H, W)`` the renderer's instance ids, ``instances`` those
    of the targets with their masks in the sources."""

    entries: list[SplitEntry]
    images: torch.Tensor
    K: torch.Tensor
    ids: torch.Tensor
    instances: Instances


@dataclass(frozen=True)
class ObjectPair:
    """One (target instance ``n``, source ``j``) pair of image ``b``: its track, the object's record
    at the target frame (``class``, ``moving`` ...), its true motion ``T_obj`` (source camera frame)
    and the true ego motion ``T_ego`` (target camera to source camera), both ``(4, 4)`` float64."""

    n: int
    j: int
    offset: int
    track: int
    obj: dict[str, Any]
    T_obj: np.ndarray
    T_ego: np.ndarray


class TestSnippets:
    """The test snippets of ``params``'s KITTI root at ``size`` (default: the network size).

    ``what`` names the caller in the error raised when no test image qualifies."""

    def __init__(self, params, what: str, size: tuple[int, int] | None = None):
        root = params.data.root("kitti")
        self.height, self.width = size or (params.data.height, params.data.width)
        self.frames = ci.InstanceKittiFrames(root, self.height, self.width)
        self.drives = Drives(root)
        entries = [e for e in read_test_split(root)
                   if e.cam == 2 and synth_gt.has_synth_gt(self.drives(e.folder).path)]
        self.entries = [e for e in entries
                        if e.frame - 1 >= 0 and e.frame + 1 in set(self.drives(e.folder).frame_ids(2))]
        if not self.entries:
            raise UserError(f"{what}: no left test image with synthetic GT and both neighbours")
        self._instance_cfg = params.ch4.instance
        self._tables: dict[str, tuple[dict, np.ndarray]] = {}

    def batches(self, desc: str, progress: bool = True) -> Iterator[SnippetBatch]:
        cfg = self._instance_cfg
        for k in tqdm(range(0, len(self.entries), BATCH), desc=desc, unit="batch", disable=not progress):
            chunk = self.entries[k:k + BATCH]
            snippets = [[self.frames(sequence_name(e.folder, 2), e.frame + o) for o in (-1, 0, 1)] for e in chunk]
            images = torch.stack([torch.stack([torch.from_numpy(f["image"]).permute(2, 0, 1).float() / 255
                                               for f in snip]) for snip in snippets])
            K = torch.stack([torch.from_numpy(snip[1]["K"]) for snip in snippets])
            ids = torch.stack([torch.stack([torch.from_numpy(f["instance"]).long() for f in snip])
                               for snip in snippets])
            inst = instances_from_ids(ids[:, 1], ids[:, [0, 2]], cfg.max_instances, cfg.min_instance_pixels)
            yield SnippetBatch(chunk, images, K, ids, inst)

    def gt_depth(self, entry: SplitEntry) -> np.ndarray:
        """The renderer's dense depth of the entry's frame, at its native size."""
        return synth_gt.read_dense_depth(self.drives(entry.folder).path, entry.frame, 2)

    def pairs(self, batch: SnippetBatch, b: int) -> Iterator[ObjectPair]:
        """The (valid target instance, source) pairs of image ``b`` whose object is known in both
        frames and visible in the source, instance-major."""
        entry, inst = batch.entries[b], batch.instances
        if entry.folder not in self._tables:
            path = self.drives(entry.folder).path
            self._tables[entry.folder] = (synth_gt.read_objects(path), synth_gt.read_camera_poses(path))
        objects, T_wc = self._tables[entry.folder]
        for n in range(inst.ids.shape[1]):
            if not inst.valid[b, n]:
                continue
            track = int(inst.ids[b, n]) % INSTANCE_ID_BASE
            for j, offset in enumerate(OFFSETS):
                s = entry.frame + offset
                obj_t, obj_s = objects.get(entry.frame, {}).get(track), objects.get(s, {}).get(track)
                if obj_t is None or obj_s is None or not inst.source_valid[b, j, n]:
                    continue
                yield ObjectPair(n, j, offset, track, obj_t,
                                 true_object_motion(T_wc[s], obj_t["T_world_obj"], obj_s["T_world_obj"]),
                                 np.linalg.inv(T_wc[s]) @ T_wc[entry.frame])
