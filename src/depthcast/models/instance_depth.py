"""The chapter-4 model ("ours"): depth, ego pose and piece-wise rigid instance poses on one pyramid.

Thesis ch4 "Method" / fig:iros_architecture: a backbone + BiFPN (:class:`~depthcast.models.fpn.FeaturePyramid`,
a duplicate of the frozen segmenter's, so segmentation is untouched) gives ``P_4 .. P_32`` of the
target and the sources; the depth head reads the target's, the ego-pose head ``P_4`` of all
frames, the instance pose head ROI-pools every proposal in every frame
(:mod:`depthcast.models.instance_pose`). The outputs are what the per-instance warping
(eq:iros_warping, :func:`depthcast.geometry.instance_warp`) consumes: ``T_s_t`` per source and
``T_o^i`` per instance and source, the latter acting in the source camera frame (the thesis's
order ``T_o^i T_s_t``, ``instance_pose_frame="source"``).

The ablations of tab:ablations are options of this model (``ego_level``, ``shared_backbone``,
``piecewise``, the pyramid), set per entry of ``ch4.variants`` in params.yaml
(:func:`depthcast.experiments.ch4_instance.ours_options`): A1 a ResNet backbone (ego pose from
its last stage), A2-A4 the ego-pose input level P16/P8/P4, all with a separate pose backbone and
rigid scene; A5 depth and pose share one backbone, still rigid; A6 adds the piece-wise rigid
instance poses; A7 (= ours) is A6 with a larger backbone.

A variable number of instances per image is padded to ``N`` (at most ``max_instances``) with a
validity mask (:func:`pad_instances`); padded instances get the identity pose and an empty mask.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn
from torchvision.ops import masks_to_boxes

from depthcast.models.depth_decoder import sigmoid_to_depth
from depthcast.models.fpn import FeaturePyramid, FPNOptions, level_index
from depthcast.models.instance_pose import (DepthHead, EgoPoseHead, InstancePoseHead, InstancePoseOptions,
                                            pose_vectors_to_matrices)


@dataclass(frozen=True)
class InstanceDepthOptions:
    """Everything that defines the model (the lead's ``ch4.ours`` params section maps onto this)."""

    fpn: FPNOptions = field(default_factory=FPNOptions)
    pose_fpn: FPNOptions | None = None     # backbone of the pose heads when not shared (None: like fpn)
    shared_backbone: bool = True           # A5-A7: one backbone/FPN for depth and both pose heads
    ego_level: int = 4                     # pyramid stride the ego-pose head reads (A2 16, A3 8, A4 4)
    ego_width: int = 64                    # thesis 256
    piecewise: bool = True                 # A6/A7: instance poses; False: every instance has the identity
    instance: InstancePoseOptions = field(default_factory=InstancePoseOptions)
    decoder_channels: tuple[int, ...] = (16, 32, 64, 128, 256)
    scales: int = 4
    num_sources: int = 2
    min_depth: float = 0.1
    max_depth: float = 100.0
    max_instances: int = 16                # N_max after NMS (thesis: N = 1000 proposals before NMS)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "InstanceDepthOptions":
        """From a plain (params.yaml) mapping; nested ``fpn``, ``pose_fpn``, ``instance`` mappings."""
        v = dict(values)
        for key, sub in (("fpn", FPNOptions), ("pose_fpn", FPNOptions), ("instance", InstancePoseOptions)):
            if isinstance(v.get(key), Mapping):
                v[key] = sub(**v[key])
        if "decoder_channels" in v:
            v["decoder_channels"] = tuple(v["decoder_channels"])
        unknown = set(v) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown instance-depth option(s): {', '.join(sorted(unknown))}")
        return cls(**v)


@dataclass
class InstanceDepthOutput:
    """What :meth:`InstanceDepthModel.forward` returns.

    ``disps``: sigmoid maps per scale ``(B, 1, H / 2^l, W / 2^l)``, full resolution first (the
    input of :func:`~depthcast.losses.reprojection.self_supervised_loss`); ``depths`` the same as
    depth; ``ego_poses`` ``(B, s, 4, 4)`` ``T_s_t``; ``instance_poses`` ``(B, N, s, 4, 4)``
    ``T_o^i`` in the source camera frame (identity where ``valid`` is False or ``piecewise`` is
    off); ``valid`` ``(B, N)``; ``ego_vectors`` / ``instance_vectors`` the raw 6-vectors. Depths and
    poses are float32 even under bf16 autocast (the geometry and losses run in fp32).
    """

    disps: list[torch.Tensor]
    depths: list[torch.Tensor]
    ego_poses: torch.Tensor
    instance_poses: torch.Tensor
    valid: torch.Tensor
    ego_vectors: torch.Tensor
    instance_vectors: torch.Tensor | None


class InstanceDepthModel(nn.Module):
    """Depth + ego pose + instance poses (thesis ch4, fig:iros_architecture; ablations A1-A7)."""

    def __init__(self, options: InstanceDepthOptions = InstanceDepthOptions()):
        super().__init__()
        o = self.options = options
        level_index(o.ego_level)  # validates
        self.depth_fpn = FeaturePyramid(o.fpn)
        self.pose_fpn = None if o.shared_backbone else FeaturePyramid(o.pose_fpn or o.fpn)
        pose_channels = (self.pose_fpn or self.depth_fpn).channels
        self.depth_head = DepthHead(self.depth_fpn.stem_channels, self.depth_fpn.channels, o.decoder_channels,
                                    o.scales)
        self.ego_head = EgoPoseHead(pose_channels, o.num_sources, o.ego_width)
        self.instance_head = InstancePoseHead(pose_channels, o.num_sources, o.instance) if o.piecewise else None

    def to_depth(self, sigma: torch.Tensor) -> torch.Tensor:
        return sigmoid_to_depth(sigma, self.options.min_depth, self.options.max_depth)

    def depth_outputs(self, image: torch.Tensor) -> list[torch.Tensor]:
        """Test time: only the depth network, one pass of ``I_t`` ``(B, 3, H, W)``; sigmoid maps."""
        return self.depth_head(*self.depth_fpn(image))

    def forward(self, target: torch.Tensor, sources: torch.Tensor, boxes: torch.Tensor | None = None,
                valid: torch.Tensor | None = None) -> InstanceDepthOutput:
        """Args:
            target: ``(B, 3, H, W)`` in [0, 1].
            sources: ``(B, s, 3, H, W)``, in the order of the ego/instance pose outputs.
            boxes: ``(B, N, 4)`` instance boxes of the target in pixels (x1, y1, x2, y2), or None (N = 0).
            valid: ``(B, N)`` bool (default: all valid).
        """
        B, S = sources.shape[:2]
        if S != self.options.num_sources:
            raise ValueError(f"model built for {self.options.num_sources} sources, got {S}")
        if boxes is None:
            boxes = target.new_zeros(B, 0, 4)
        N = boxes.shape[1]
        if valid is None:
            valid = torch.ones(B, N, dtype=torch.bool, device=target.device)
        valid = valid.bool()
        frames = torch.cat([target, sources.transpose(0, 1).flatten(0, 1)])     # frame-major (s+1) B
        if self.pose_fpn is None:
            # shared backbone: one pass over all frames, the depth head takes the target's share
            stem, pyramid = self.depth_fpn(frames)
            stem_t, pyr_t = stem[:B], [p[:B] for p in pyramid]
            pose_pyr = pyramid
        else:
            stem_t, pyr_t = self.depth_fpn(target)
            _, pose_pyr = self.pose_fpn(frames)
        disps = self.depth_head(stem_t, pyr_t)
        per_frame = [[p[f * B:(f + 1) * B] for p in pose_pyr] for f in range(S + 1)]  # [frame][level]
        lvl = level_index(self.options.ego_level)
        ego_vec = self.ego_head(per_frame[0][lvl], [per_frame[f][lvl] for f in range(1, S + 1)])
        ego = pose_vectors_to_matrices(ego_vec.float())  # geometry in fp32, also under bf16 autocast
        inst_vec = None
        if self.instance_head is not None:
            inst_vec = self.instance_head(per_frame[0], per_frame[1:], boxes, valid, tuple(target.shape[-2:]))
            inst = pose_vectors_to_matrices(inst_vec.float())                   # zero vectors -> identity
        else:
            inst = torch.eye(4, dtype=ego.dtype, device=ego.device).expand(B, N, S, 4, 4).clone()
        return InstanceDepthOutput(disps=disps, depths=[self.to_depth(d.float()) for d in disps], ego_poses=ego,
                                   instance_poses=inst, valid=valid, ego_vectors=ego_vec, instance_vectors=inst_vec)


# ------------------------------------------------------------------------ variable instance counts
def mask_boxes(masks: torch.Tensor) -> torch.Tensor:
    """``(n, H, W)`` bool masks -> ``(n, 4)`` boxes (x1, y1, x2, y2) enclosing the pixels (pixel edges).

    ``masks_to_boxes`` gives the extreme pixel *indices*; +1 on x2, y2 makes a one-pixel mask a
    box of width 1 (Mask R-CNN rejects zero-width boxes). Empty masks give a zero box.
    """
    if masks.shape[0] == 0:
        return masks.new_zeros(0, 4, dtype=torch.float32)
    boxes = masks_to_boxes(masks.bool())
    boxes[:, 2:] += 1.0
    return boxes * masks.flatten(1).any(1, keepdim=True).float()


def pad_instances(masks: Sequence[torch.Tensor], n_max: int, scores: Sequence[torch.Tensor] | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pad a per-image list of instance masks to a batch.

    Args:
        masks: ``B`` tensors ``(n_b, H, W)`` (bool or {0, 1}), any ``n_b >= 0``.
        n_max: the padded size cap; images with more instances keep the ``n_max`` highest-scoring
            (``scores``, e.g. the segmenter's) or, without scores, the largest.
        scores: optional ``B`` tensors ``(n_b,)``.

    Returns:
        ``masks`` ``(B, N, H, W)`` bool, ``boxes`` ``(B, N, 4)`` float pixels, ``valid`` ``(B, N)``
        bool, with ``N = min(n_max, max_b n_b)`` (0 when no image has an instance).
    """
    if not masks:
        raise ValueError("pad_instances needs at least one image")
    H, W = masks[0].shape[-2:]
    kept = []
    for b, m in enumerate(masks):
        m = m.bool()
        if m.shape[0] > n_max:
            key = scores[b] if scores is not None else m.flatten(1).sum(1).float()
            m = m[key.argsort(descending=True)[:n_max]]
        kept.append(m)
    N = max((m.shape[0] for m in kept), default=0)
    device = masks[0].device
    out = torch.zeros(len(kept), N, H, W, dtype=torch.bool, device=device)
    boxes = torch.zeros(len(kept), N, 4, device=device)
    valid = torch.zeros(len(kept), N, dtype=torch.bool, device=device)
    for b, m in enumerate(kept):
        n = m.shape[0]
        out[b, :n], boxes[b, :n], valid[b, :n] = m, mask_boxes(m), True
    return out, boxes, valid


def first_cover(masks: torch.Tensor, dim: int) -> torch.Tensor:
    """Bool masks made disjoint along ``dim``: a pixel stays with the first instance covering it."""
    m = masks.bool()
    taken = torch.cumsum(m.int(), dim=dim) - m.int()   # instances before i covering the pixel
    return m & (taken == 0)


def warp_masks(masks: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``(B, N, H, W)`` float masks for :func:`~depthcast.geometry.instance_warp`: padding zeroed,
    overlaps resolved to the first (highest-ranked) instance so that the masks are disjoint."""
    return first_cover(masks.bool() & valid[..., None, None], dim=1).float()
