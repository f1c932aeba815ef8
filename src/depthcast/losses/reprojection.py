"""The self-supervised view-synthesis objective: minimum reprojection, auto-masking, multi-scale.

Thesis chapter 5 "Objective functions" (auto-masking ``mu``, ``L = sum_l [mu L_p + alpha_d L_s]``)
and chapter 6 "Objective functions" (minimum of the reprojection errors over the sources).
The per-pixel error is :func:`~depthcast.losses.photometric.photometric_error` (eq:ssim), the
warp :func:`~depthcast.geometry.inverse_warp` (eq:warpin_with_op).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from depthcast.geometry import instance_warp, invert_intrinsics, inverse_warp, scale_intrinsics
from depthcast.losses.photometric import edge_aware_smoothness, photometric_error

# Subtracted from the identity error so that a tie, up to float round-off (a static camera, a
# textureless region), counts as "warping did not help" and is masked: deterministic where
# monodepth2 adds random noise of this size to break the same ties.
IDENTITY_TIE_BREAK = 1e-5


@dataclass(frozen=True)
class ObjectiveOptions:
    """Switches of the objective (``chN.loss`` in params.yaml)."""

    ssim_alpha: float = 0.15          # weight of the L1 term in eq:ssim
    smoothness: float = 1e-3          # alpha_d; divided by 2**scale at scale s
    scales: int = 4                   # decoder outputs used (1 = full resolution only)
    min_reprojection: bool = True     # min over sources (else their mean)
    automask: bool = True             # identity-reprojection auto-mask
    upsample: bool = True             # compute the error at full resolution for every scale

    @classmethod
    def from_config(cls, cfg) -> "ObjectiveOptions":
        return cls(**cfg.model_dump())


def reprojection_term(reprojection: torch.Tensor, identity: torch.Tensor | None,
                      min_over_sources: bool = True, keep: torch.Tensor | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Combine per-source errors into the masked photometric loss ``mean(mu L_p)``.

    Args:
        reprojection: ``(B, S, H, W)`` error of each source warped into the target.
        identity: ``(B, S, H, W)`` error of each *unwarped* source, or None (no auto-mask).
        min_over_sources: ``L_p = min_s reprojection`` (occlusion handling, thesis ch6);
            else the mean over sources.
        keep: optional ``(B, 1, H, W)`` {0, 1} map of the pixels that count at all (ManyDepth's
            consistency mask drops the others from the photometric term); the mean stays over
            all pixels.

    Returns:
        ``(loss, mu)``: the scalar mean over pixels of ``mu * L_p``, and the ``(B, 1, H, W)``
        float share of sources kept at each pixel (the binary mask ``mu`` when taking the minimum).
        With the minimum, ``mu = [min_s reprojection < min_s identity]`` (thesis ch6's
        Iverson bracket); with the mean, each source is masked by its own identity error.
    """
    if identity is not None and identity.shape != reprojection.shape:
        raise ValueError(f"identity {tuple(identity.shape)} and reprojection {tuple(reprojection.shape)} differ")
    if keep is not None:
        _, mu = reprojection_term(reprojection, identity, min_over_sources)
        keep = keep.to(reprojection.dtype)
        if min_over_sources:
            return (mu * keep * reprojection.min(dim=1, keepdim=True).values).mean(), mu * keep
        per_source = (reprojection < identity).to(reprojection.dtype) if identity is not None \
            else torch.ones_like(reprojection)
        return (per_source * keep * reprojection).mean(), mu * keep
    if min_over_sources:
        best = reprojection.min(dim=1, keepdim=True).values
        if identity is None:
            return best.mean(), torch.ones_like(best)
        mu = (best < identity.min(dim=1, keepdim=True).values).to(best.dtype)
        return (mu * best).mean(), mu
    if identity is None:
        return reprojection.mean(), torch.ones_like(reprojection[:, :1])
    keep = (reprojection < identity).to(reprojection.dtype)
    return (keep * reprojection).mean(), keep.mean(dim=1, keepdim=True)


def self_supervised_loss(
    target: torch.Tensor,
    sources: torch.Tensor,
    disps: Sequence[torch.Tensor],
    T_source_target: torch.Tensor,
    K: torch.Tensor,
    to_depth: Callable[[torch.Tensor], torch.Tensor],
    options: ObjectiveOptions = ObjectiveOptions(),
    *,
    instance_masks: torch.Tensor | None = None,
    instance_poses: torch.Tensor | None = None,
    exclude: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``L = (1/l) sum_l [mu L_p + alpha_d / 2^l L_s]`` over the decoder's scales.

    Args:
        target: ``(B, 3, H, W)`` target image ``I_t`` (not colour-jittered).
        sources: ``(B, S, 3, H, W)`` source images.
        disps: decoder outputs (sigmoid, ``(B, 1, H / 2^l, W / 2^l)``), full resolution first; only
            the first ``options.scales`` are used.
        T_source_target: ``(B, S, 4, 4)`` target-to-source pose per source.
        K: ``(B, 3, 3)`` intrinsics of the full-resolution images.
        to_depth: maps a sigmoid output to depth (the decoder's ``D = 1 / (a sigma + b)``).
        instance_masks: optional ``(B, N, H, W)`` disjoint masks of the target's instances; with
            ``instance_poses`` ``(B, S, N, 4, 4)`` (``T_o^i`` per source, in the source frame) the
            sources are warped piece-wise rigidly (thesis ch4 eq:iros_warping,
            :func:`~depthcast.geometry.instance_warp`) instead of rigidly.
        exclude: optional ``(B, 1, H, W)`` bool, pixels left out of the photometric term at
            every scale (ManyDepth's consistency mask, where a separate loss supervises them).

    All sources of all images are warped in one batched call per scale; the identity errors
    (which do not depend on depth) are computed once, not once per scale.

    Returns:
        ``(loss, logs)`` with the photometric and smoothness parts and the auto-mask's kept share.
    """
    B, S, _, H, W = sources.shape
    if (instance_masks is None) != (instance_poses is None):
        raise ValueError("instance_masks and instance_poses go together: give both or neither")
    if instance_poses is not None and (instance_poses.shape[:2] != (B, S) or instance_masks.shape[0] != B
                                       or instance_poses.shape[2] != instance_masks.shape[1]):
        raise ValueError(f"instance_poses must be (B, S, N, 4, 4) = ({B}, {S}, N, 4, 4) for masks (B, N, H, W), "
                         f"got {tuple(instance_poses.shape)} and {tuple(instance_masks.shape)}")
    if len(disps) < options.scales:
        raise ValueError(f"{options.scales} scales requested but the decoder gave {len(disps)}")
    flat_sources = sources.flatten(0, 1)
    flat_T = T_source_target.flatten(0, 1)
    photometric = torch.zeros((), device=target.device)
    smoothness = torch.zeros((), device=target.device)
    kept = torch.zeros((), device=target.device)
    identity_cache: dict[tuple[int, int], torch.Tensor | None] = {}
    for scale, disp in enumerate(disps[: options.scales]):
        if options.upsample or disp.shape[-2:] == (H, W):
            size, tgt, src, K_s = (H, W), target, flat_sources, K
            if disp.shape[-2:] != (H, W):
                disp_for_warp = F.interpolate(disp, size=(H, W), mode="bilinear", align_corners=False)
            else:
                disp_for_warp = disp
        else:  # the error at the scale's own resolution, intrinsics scaled to it
            size = tuple(disp.shape[-2:])
            tgt = F.interpolate(target, size=size, mode="area")
            src = F.interpolate(flat_sources, size=size, mode="area")
            K_s = scale_intrinsics(K, size[1] / W, size[0] / H)
            disp_for_warp = disp
        K_rep = K_s.repeat_interleave(S, dim=0)
        tgt_rep = tgt.repeat_interleave(S, dim=0)
        if size not in identity_cache:
            identity_cache[size] = (
                photometric_error(tgt_rep, src, options.ssim_alpha).view(B, S, *size) - IDENTITY_TIE_BREAK
                if options.automask else None)
        depth = to_depth(disp_for_warp).repeat_interleave(S, dim=0)
        if instance_masks is None:
            warped, _ = inverse_warp(src, depth, flat_T, K_rep, padding="border", K_inv=invert_intrinsics(K_rep))
        else:  # each (image, source) pair: the image's masks, that source's instance poses
            masks = instance_masks.float()
            if masks.shape[-2:] != size:
                masks = F.interpolate(masks, size=size, mode="nearest")
            warped, _ = instance_warp(src, depth, flat_T, K_rep, masks.repeat_interleave(S, dim=0),
                                      instance_poses.flatten(0, 1), padding="border", K_inv=invert_intrinsics(K_rep))
        reprojection = photometric_error(tgt_rep, warped, options.ssim_alpha).view(B, S, *size)
        keep = None
        if exclude is not None:
            keep = (~exclude.bool()).float()
            if keep.shape[-2:] != size:
                keep = F.interpolate(keep, size=size, mode="nearest")
        term, mu = reprojection_term(reprojection, identity_cache[size], options.min_reprojection, keep)
        photometric = photometric + term
        image_at_scale = target if disp.shape[-2:] == (H, W) else F.interpolate(target, size=disp.shape[-2:],
                                                                                mode="area")
        smoothness = smoothness + edge_aware_smoothness(disp, image_at_scale) / 2**scale
        kept = kept + mu.mean()
    n = options.scales
    loss = (photometric + options.smoothness * smoothness) / n
    return loss, {"photometric": photometric.detach() / n, "smoothness": smoothness.detach() / n,
                  "automask_kept": kept.detach() / n}


@dataclass(frozen=True)
class TargetView:
    """One target of the multi-target objective and what is warped into it.

    ``target`` ``(B, 3, H, W)``: the frame reconstructed (``I_tgt``; chapter 5: the future frame
    ``I_{t+n}``); ``sources`` ``(B, S, 3, H, W)``: the frames warped into it (chapter 6: its
    ``tgt ± 1`` neighbours; chapter 5: the last context frame ``I_t``; stereo: the other camera);
    ``disps``: the decoder's sigmoid maps of the target's depth (chapter 5: the *forecast*
    ``D_{t+n}``), full resolution first; ``T_source_target`` ``(B, S, 4, 4)`` target-to-source
    poses (forecast, predicted or the known stereo extrinsics). The optional instance masks /
    poses and excluded pixels are those of :func:`self_supervised_loss`.
    """

    target: torch.Tensor
    sources: torch.Tensor
    disps: Sequence[torch.Tensor]
    T_source_target: torch.Tensor
    instance_masks: torch.Tensor | None = None
    instance_poses: torch.Tensor | None = None
    exclude: torch.Tensor | None = None


def multi_target_loss(
    views: Sequence[TargetView],
    K: torch.Tensor,
    to_depth: Callable[[torch.Tensor], torch.Tensor],
    options: ObjectiveOptions = ObjectiveOptions(),
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The self-supervised objective over several targets: ``L = sum_tgt L(I_tgt)``.

    Thesis ch6 "Objective functions" (sec:objectivefn, the final loss
    ``L = 1/m sum_m sum_tgt sum_l [mu L_ph(I_tgt) + alpha_s L_s(D_tgt)]``, tgt in {0, 1, 3, 5}):
    each target's term is :func:`self_supervised_loss` (min-reprojection over *its own* sources,
    auto-mask, smoothness, the mean over the decoder's scales and pixels), and the terms are
    summed over the targets. Chapter 5 (sec:objetives) is the case of one view: the target
    ``I_{t+n}``, the source ``I_t``, the forecast depth and pose.

    Args:
        views: one :class:`TargetView` per target (at least one).
        K: ``(B, 3, 3)`` intrinsics of the full-resolution images (shared by the views).
        to_depth: the decoder's sigmoid-to-depth map.

    Returns:
        ``(loss, logs)``: logs ``photometric`` and ``smoothness`` summed over the targets like the
        loss, ``automask_kept`` their mean, and ``loss/<i>`` each view's term. A single view gives
        exactly :func:`self_supervised_loss`'s loss.
    """
    if not views:
        raise ValueError("multi_target_loss needs at least one target view")
    total: torch.Tensor | None = None
    sums: dict[str, torch.Tensor] = {}
    per_view: dict[str, torch.Tensor] = {}
    for i, v in enumerate(views):
        extra = {}
        if v.instance_masks is not None or v.instance_poses is not None:
            extra = dict(instance_masks=v.instance_masks, instance_poses=v.instance_poses)
        loss, logs = self_supervised_loss(v.target, v.sources, v.disps, v.T_source_target, K, to_depth, options,
                                          exclude=v.exclude, **extra)
        total = loss if total is None else total + loss
        for key, value in logs.items():
            sums[key] = value if key not in sums else sums[key] + value
        per_view[f"loss/{i}"] = loss.detach()
    sums["automask_kept"] = sums["automask_kept"] / len(views)
    return total, {**sums, **per_view}


def snippet_views(spec, images: torch.Tensor, disps: Mapping[int, Sequence[torch.Tensor]],
                  poses: Mapping[int, torch.Tensor]) -> list[TargetView]:
    """The :class:`TargetView` of every target of a :class:`~depthcast.data.sequences.SnippetSpec`.

    ``images`` ``(B, T, 3, H, W)`` in ``spec.offsets`` order (a snippet batch's ``image``);
    ``disps[tgt]`` the decoder outputs of target offset ``tgt``; ``poses[tgt]`` ``(B, S, 4, 4)``
    ``T_source_target`` for ``spec.sources[tgt]`` in that order.
    """
    views = []
    for tgt in spec.targets:
        if tgt not in disps or tgt not in poses:
            raise ValueError(f"snippet {spec.name!r}: no depth or poses given for target {tgt}")
        views.append(TargetView(images[:, spec.position(tgt)], images[:, list(spec.source_positions(tgt))],
                                disps[tgt], poses[tgt]))
    return views
