"""Insta-DM-style baseline (Lee et al. 2021): an object PoseNet on masked RGB pairs, composed with the ego pose.

Thesis ch4 ("Dynamic and static evaluation"): Insta-DM's ``O_psi: R^{2 x H x W x 3} -> R^6`` takes
the target and source images masked with one object's *matched* binary instance masks
``(M_t^i, M_s^i)`` and gives that object's 6-DoF motion. As in Insta-DM, the source and its mask
are first inverse-warped into the target view with the ego motion (depth and ego pose
detached), so the object network sees the object's motion *residual to the ego motion*, a
transform acting in the target camera frame, ``X_s = T_s_t T_o^{i,tgt} X_t``. The model returns it
converted to the source frame, ``T_o^i = T_s_t T_o^{i,tgt} T_s_t^-1``, so that its outputs feed
:func:`depthcast.geometry.instance_warp` exactly like the chapter's own model
(``instance_pose_frame="source"``, eq:iros_warping's order ``T_o^i T_s_t``).

Matching: :func:`match_instances` pairs the target's instances with a source's by mask IoU
(Hungarian assignment; Insta-DM matches the ego-warped source masks the same way), or the
caller passes masks already matched by track id.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

from depthcast.geometry import compose, invert_se3, inverse_warp, pose_vec_to_matrix
from depthcast.models.depth_decoder import DepthDecoder, sigmoid_to_depth
from depthcast.models.encoders import Encoder
from depthcast.models.instance_segmenter import mask_iou
from depthcast.models.pose import PoseNet, pair_to_source_target


def match_instances(target_masks: torch.Tensor, source_masks: torch.Tensor, target_valid: torch.Tensor,
                    source_valid: torch.Tensor, min_iou: float = 0.1) -> torch.Tensor:
    """For each target instance, the index of its source instance, or -1.

    Args:
        target_masks: ``(B, N, H, W)``; source_masks: ``(B, M, H, W)`` (best ego-warped into the target view).
        target_valid, source_valid: ``(B, N)``, ``(B, M)`` bool.
        min_iou: pairs below this IoU stay unmatched.

    Returns ``(B, N)`` long. One-to-one (Hungarian assignment maximising the total IoU).
    """
    B, N = target_masks.shape[:2]
    out = torch.full((B, N), -1, dtype=torch.long, device=target_masks.device)
    for b in range(B):
        ti = target_valid[b].nonzero()[:, 0]
        si = source_valid[b].nonzero()[:, 0]
        if len(ti) == 0 or len(si) == 0:
            continue
        iou = mask_iou(target_masks[b, ti].bool().cpu(), source_masks[b, si].bool().cpu())
        rows, cols = linear_sum_assignment(-iou.numpy())
        for r, c in zip(rows, cols):
            if iou[r, c] >= min_iou:
                out[b, ti[r]] = si[c]
    return out


def gather_matched(source_masks: torch.Tensor, match: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, M, H, W)`` source masks, ``(B, N)`` match -> ``(B, N, H, W)`` masks in target order, ``(B, N)`` valid."""
    B, N = match.shape
    H, W = source_masks.shape[-2:]
    valid = match >= 0
    if source_masks.shape[1] == 0:
        return source_masks.new_zeros(B, N, H, W), valid
    idx = match.clamp_min(0)[..., None, None].expand(B, N, H, W)
    gathered = torch.gather(source_masks, 1, idx)
    return gathered * valid[..., None, None].to(gathered.dtype), valid


class ObjectPoseNet(nn.Module):
    """``O_psi``: one object's motion from its masked target and (ego-warped) masked source.

    ``forward(target, source, target_masks, source_masks, valid)``: images ``(B, 3, H, W)``,
    masks ``(B, N, H, W)``, valid ``(B, N)`` -> ``(B, N, 6)`` axis-angle + translation (zero on
    invalid instances). Only valid instances are run through the network (one image pair each).
    """

    def __init__(self, encoder: str = "resnet18", weights=None):
        super().__init__()
        self.net = PoseNet(encoder, weights=weights)

    def forward(self, target: torch.Tensor, source: torch.Tensor, target_masks: torch.Tensor,
                source_masks: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        B, N = valid.shape
        out = target.new_zeros(B, N, 6)
        b, n = valid.nonzero(as_tuple=True)
        if len(b) == 0:
            # no instance: one blank pair keeps the network in the graph with zero gradients (DDP)
            aa, tr = self.net(target[:1] * 0, source[:1] * 0)
            return out + 0 * (aa.sum() + tr.sum())
        mt = target_masks[b, n][:, None].to(target.dtype)
        ms = source_masks[b, n][:, None].to(source.dtype)
        aa, tr = self.net(target[b] * mt, source[b] * ms)
        return out.index_put((b, n), torch.cat([aa, tr], dim=1).to(out.dtype))


@dataclass(frozen=True)
class InstaDMOptions:
    encoder: str = "resnet18"
    encoder_weights: str | None = None
    decoder_channels: tuple[int, ...] = (16, 32, 64, 128, 256)
    scales: int = 4
    pose_encoder: str = "resnet18"
    pose_weights: str | None = None
    object_encoder: str = "resnet18"
    object_weights: str | None = None
    min_depth: float = 0.1
    max_depth: float = 100.0
    warp_source_by_ego: bool = True      # Insta-DM: the object net sees the ego-warped source

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "InstaDMOptions":
        v = {k: tuple(x) if isinstance(x, list) else x for k, x in dict(values).items()}
        unknown = set(v) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown Insta-DM option(s): {', '.join(sorted(unknown))}")
        return cls(**v)


@dataclass
class InstaDMOutput:
    """``disps``/``depths`` per scale (full resolution first), ``ego_poses`` ``(B, s, 4, 4)`` ``T_s_t``,
    ``instance_poses`` ``(B, N, s, 4, 4)`` ``T_o^i`` in the source frame (identity where not valid),
    ``valid`` ``(B, N, s)``: the instance has a matched mask in that source."""

    disps: list[torch.Tensor]
    depths: list[torch.Tensor]
    ego_poses: torch.Tensor
    instance_poses: torch.Tensor
    valid: torch.Tensor


class InstaDMModel(nn.Module):
    """Depth network, ego PoseNet and object PoseNet (Insta-DM-style)."""

    def __init__(self, options: InstaDMOptions = InstaDMOptions()):
        super().__init__()
        o = self.options = options
        self.encoder = Encoder(o.encoder, weights=o.encoder_weights)
        self.decoder = DepthDecoder(self.encoder.channels, o.decoder_channels, scales=o.scales)
        self.pose = PoseNet(o.pose_encoder, weights=o.pose_weights)
        self.object_pose = ObjectPoseNet(o.object_encoder, weights=o.object_weights)

    def to_depth(self, sigma: torch.Tensor) -> torch.Tensor:
        return sigmoid_to_depth(sigma, self.options.min_depth, self.options.max_depth)

    def depth_outputs(self, image: torch.Tensor) -> list[torch.Tensor]:
        return self.decoder(self.encoder(image))

    def forward(self, target: torch.Tensor, sources: torch.Tensor, K: torch.Tensor, target_masks: torch.Tensor,
                source_masks: torch.Tensor, valid: torch.Tensor,
                source_is_earlier: Sequence[bool] = (True, False)) -> InstaDMOutput:
        """Args:
            target: ``(B, 3, H, W)``; sources: ``(B, s, 3, H, W)``; K: ``(B, 3, 3)``.
            target_masks: ``(B, N, H, W)`` the target's instances.
            source_masks: ``(B, s, N, H, W)`` each source's mask of the *same* instances (matched,
                e.g. by :func:`match_instances` + :func:`gather_matched`, or by track id), in the
                source image.
            valid: ``(B, s, N)`` (or ``(B, N)`` for all sources) bool: matched and not padding.
            source_is_earlier: per source, whether it precedes the target (PoseNet's pair order).
        """
        B, S = sources.shape[:2]
        N = target_masks.shape[1]
        if valid.dim() == 2:
            valid = valid[:, None].expand(B, S, N)
        disps = self.depth_outputs(target)
        depths = [self.to_depth(d.float()) for d in disps]   # geometry in fp32 (also under autocast)
        earlier = torch.cat([sources[:, k] if e else target for k, e in enumerate(source_is_earlier)])
        later = torch.cat([target if e else sources[:, k] for k, e in enumerate(source_is_earlier)])
        aa, tr = (x.float() for x in self.pose(earlier, later))
        ego = torch.stack([pair_to_source_target(aa[k * B:(k + 1) * B], tr[k * B:(k + 1) * B], e)
                           for k, e in enumerate(source_is_earlier)], dim=1)
        eye = torch.eye(4, dtype=ego.dtype, device=ego.device)
        poses = []
        for k in range(S):
            src, m_src = sources[:, k], source_masks[:, k].to(target.dtype)
            if self.options.warp_source_by_ego and N > 0:
                # into the target view with the (detached) ego motion: the object net sees the residual
                d, T = depths[0].detach(), ego[:, k].detach()
                src, _ = inverse_warp(src, d, T, K)
                m_src, _ = inverse_warp(m_src, d, T, K, mode="nearest")
            vec = self.object_pose(target, src, target_masks, m_src, valid[:, k])   # (B, N, 6)
            vec = vec.float()
            T_o = pose_vec_to_matrix(vec[..., :3], vec[..., 3:])                     # zero -> identity
            if self.options.warp_source_by_ego:
                # target-frame residual -> source frame: T_s_t T_o T_s_t^-1 (identity stays identity)
                E = ego[:, k, None]
                T_o = compose(E, T_o, invert_se3(E))
            poses.append(torch.where(valid[:, k, :, None, None], T_o, eye))
        inst = torch.stack(poses, dim=2) if N > 0 else ego.new_zeros(B, 0, S, 4, 4)
        return InstaDMOutput(disps, depths, ego, inst, valid.transpose(1, 2))
