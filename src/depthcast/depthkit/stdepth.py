"""Chapter 6's family, STDepthFormer, and its spatio-temporal consistency objective (thesis ch6).

:class:`STDepthFormer` composes the four stages of :mod:`depthcast.models.stdepthformer`:
``forward(context (B, k, 3, H, W)) -> {tgt: sigmoid maps of D_tgt, full resolution first}`` for
the variant's targets (thesis {0, 1, 3, 5}). Its pose network (:class:`TripletPoseNet`) is used
for training only.

:class:`SpatioTemporalLoss` is sec:objectivefn: for every target ``tgt``, ``I_tgt`` reconstructed
from ``I_{tgt-1}`` and ``I_{tgt+1}`` with ``D_tgt`` and the triplet's two poses, minimum
reprojection, auto-mask, edge-aware smoothness over 4 scales, summed over the targets
(:func:`depthcast.losses.reprojection.multi_target_loss`). E3 (stereo) warps each target from the
rig's other camera with the known extrinsics instead; E2 adds ``kl_weight`` times the latent's KL.

:func:`fit_stereo_scale` gives a stereo model warm-started from a monocular one its metric scale
before training (from the stereo photometric error alone, no GT).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence

import torch
from torch import nn

from depthcast.config import Ch6NetConfig, Ch6VariantConfig
from depthcast.depthkit.common import Batch, FamilyLoss, autocast, register_loss, unwrap
from depthcast.losses.reprojection import TargetView, multi_target_loss
from depthcast.models.depth_decoder import DepthDecoder, sigmoid_to_depth
from depthcast.models.encoders import Encoder
from depthcast.models.pose import pair_to_source_target
from depthcast.models.stdepthformer import SpatioTemporalBlock, StateRollout, TripletPoseNet, context_features


class STDepthFormer(nn.Module):
    """Context frames -> depth states ``D_tgt`` for ``variant.targets`` (fig:architecture-chapter3).

    ``image_size`` ``(H, W)``: the network input, which the Swin stages are built for.
    """

    def __init__(self, cfg: Ch6NetConfig, variant: Ch6VariantConfig, context: int, image_size: tuple[int, int]):
        super().__init__()
        self.context, self.targets = int(context), tuple(variant.targets)
        self.min_depth, self.max_depth = cfg.min_depth, cfg.max_depth
        self.kl_weight = cfg.kl_weight   # E2's KL term in the loss
        self.backbone = Encoder(cfg.backbone, weights=cfg.backbone_weights, img_size=image_size,
                                options=dict(embed_dim=cfg.embed_dim, depths=tuple(cfg.depths),
                                             num_heads=tuple(cfg.heads), window_size=cfg.window))
        channels, reductions = self.backbone.channels, self.backbone.reductions
        sizes = [(image_size[0] // r, image_size[1] // r) for r in reductions]
        self.aggregate = nn.ModuleList(
            SpatioTemporalBlock(c, self.context, hw, cfg.st_embed, h, cfg.st_depth, cfg.st_window)
            for c, hw, h in zip(channels, sizes, cfg.st_heads))
        self.rollout = StateRollout(channels, sizes, self.targets, variant.state_predictor, cfg.st_embed,
                                    cfg.st_heads, cfg.st_depth, cfg.st_window)
        self.decoder = DepthDecoder(channels, cfg.decoder_channels, scales=4, reductions=reductions)
        self.pose = None if variant.stereo else TripletPoseNet(cfg.pose_encoder, cfg.pose_weights, cfg.pose_width)

    def to_depth(self, sigma: torch.Tensor, min_depth: float | None = None) -> torch.Tensor:
        """The decoder's sigmoid map as depth in ``[min_depth, max_depth]`` (default: the training range's)."""
        return sigmoid_to_depth(sigma, self.min_depth if min_depth is None else min_depth, self.max_depth)

    def forward(self, context: torch.Tensor) -> dict[int, list[torch.Tensor]]:
        if context.ndim != 5 or context.shape[1] != self.context or context.shape[2] != 3:
            raise ValueError(f"STDepthFormer of k={self.context} takes (B, {self.context}, 3, H, W) context frames, "
                             f"got {tuple(context.shape)}")
        features = context_features(self.backbone, context)
        present = [block(f) for block, f in zip(self.aggregate, features)]
        states = self.rollout(present)
        # stage 4: one decoder for every state, the states stacked on the batch
        b = context.shape[0]
        disps = self.decoder([torch.cat([states[t][s] for t in self.targets]) for s in range(len(present))])
        return {t: [d[i * b:(i + 1) * b] for d in disps] for i, t in enumerate(self.targets)}


@register_loss(STDepthFormer)
class SpatioTemporalLoss(FamilyLoss):
    """sec:objectivefn over the snippet's targets (:func:`depthcast.data.sequences.ch6`).

    Monocular: the pose network sees each target's triplet ``(tgt-1, tgt, tgt+1)`` (the
    colour-jittered frames; the loss reads the originals) and gives ``^{tgt}T_{tgt-1}`` and
    ``^{tgt+1}T_{tgt}``, turned into the target-to-source poses of the two sources. Stereo (a
    model without a pose network; the snippet must carry ``stereo_image`` / ``stereo_T``): each
    target's only source is its frame from the other camera.
    """

    def loss(self, model: nn.Module, batch: Batch):
        net = unwrap(model)
        loss, logs = multi_target_loss(self.views(model, batch), batch["K"], net.to_depth, self.options())
        # each target's term as "target_<tgt>" (fit's curves nest "a/b" under "a", and "loss" is taken)
        targets = self.objective.spec.targets
        logs = {(f"target_{targets[int(k[5:])]}" if k.startswith("loss/") else k): v for k, v in logs.items()}
        kl = net.rollout.take_kl()
        if kl is not None:
            loss = loss + net.kl_weight * kl
            logs = {**logs, "kl": kl.detach()}
        return loss, logs

    def views(self, model: nn.Module, batch: Batch) -> list[TargetView]:
        """Every target's :class:`TargetView`: the networks' forward pass (depth, and poses when monocular)."""
        spec, net = self.objective.spec, unwrap(model)
        images = batch["image"]
        aug = batch.get("image_aug", images)
        with autocast(self.objective.precision, images.device):
            disps = model(aug[:, list(spec.input_positions)])
        if set(disps) != set(spec.targets):
            raise ValueError(f"snippet {spec.name!r} has targets {spec.targets}, the model outputs {sorted(disps)}")
        views = []
        if net.pose is None:
            if "stereo_image" not in batch:
                raise ValueError("a stereo-trained STDepthFormer needs stereo snippets (SnippetSpec(stereo=True))")
            for i, tgt in enumerate(spec.targets):
                views.append(TargetView(images[:, spec.position(tgt)], batch["stereo_image"][:, i:i + 1],
                                        [d.float() for d in disps[tgt]], batch["stereo_T"][:, i:i + 1].float()))
        else:
            b = images.shape[0]
            for tgt in spec.targets:
                if tuple(spec.sources[tgt]) != (tgt - 1, tgt + 1):
                    raise ValueError(f"snippet {spec.name!r}: target {tgt} must be warped from {tgt - 1} and "
                                     f"{tgt + 1} (thesis ch6), got {spec.sources[tgt]}")
            triplets = torch.cat([aug[:, [spec.position(t - 1), spec.position(t), spec.position(t + 1)]]
                                  for t in spec.targets])
            with autocast(self.objective.precision, images.device):
                axis_angle, translation = net.pose(triplets)
            axis_angle, translation = axis_angle.float(), translation.float()
            for i, tgt in enumerate(spec.targets):
                rows = slice(i * b, (i + 1) * b)
                T = torch.stack([pair_to_source_target(axis_angle[rows, 0], translation[rows, 0], True),
                                 pair_to_source_target(axis_angle[rows, 1], translation[rows, 1], False)], dim=1)
                views.append(TargetView(images[:, spec.position(tgt)], images[:, list(spec.source_positions(tgt))],
                                        [d.float() for d in disps[tgt]], T))
        return views


def scaled_sigmoid(sigma: torch.Tensor, factor: float) -> torch.Tensor:
    """The sigmoid map whose logits are lowered by ``ln factor``: ``sigma / (sigma + (1 - sigma) factor)``.

    Where the disparity ``a sigma + b`` is far above its floor ``b`` (``sigma`` small), this
    divides it by ``factor``, so the depth is multiplied by it, while the map keeps its range.
    """
    return sigma / (sigma + (1.0 - sigma) * factor)


def fit_stereo_scale(model: STDepthFormer, loss: SpatioTemporalLoss, batches: Iterable[Batch],
                     candidates: Sequence[float]) -> dict[str, float | list[float]]:
    """Give a stereo model warm-started from a monocular one its metric scale, before training.

    A stereo model (E3) learns metric depth from the rig's known baseline, but one warm-started
    from a monocular model starts at that model's arbitrary scale (on the synthetic street about
    1/100 of metres): its warps land far from the true correspondences, and training does not
    recover (measured: the depth maps flatten instead). Each candidate factor's depth
    (:func:`scaled_sigmoid` of the warm-started maps) is scored by the stereo photometric error
    over the views of ``batches`` (plain minimum reprojection, no auto-mask: the mask would hide
    the pixels a wrong scale misplaces); no GT is read. The best factor is then built into the
    decoder: every sigmoid head's bias is lowered by its log, which maps the same features to
    that depth. Returns the factor and every candidate's error.
    """
    net = unwrap(model)
    if net.pose is not None:
        raise ValueError("fit_stereo_scale is for a stereo-trained STDepthFormer (no pose network)")
    options = dataclasses.replace(loss.objective.options, automask=False)
    errors = torch.zeros(len(candidates))
    was_training = net.training
    net.eval()
    with torch.no_grad():
        for batch in batches:
            views = loss.views(model, batch)
            for i, factor in enumerate(candidates):
                scaled = [dataclasses.replace(v, disps=[scaled_sigmoid(d, factor) for d in v.disps]) for v in views]
                errors[i] += multi_target_loss(scaled, batch["K"], net.to_depth, options)[1]["photometric"]
        best = float(candidates[int(errors.argmin())])
        for head in net.decoder.heads:   # the sigmoid heads' logits (DepthDecoder, as its initial_sigmoid)
            head.conv.bias -= math.log(best)
    net.train(was_training)
    return {"factor": best, "candidates": [float(c) for c in candidates], "photometric": errors.tolist()}


def predict_states(model: STDepthFormer, frames: torch.Tensor, min_depth: float) -> dict[int, torch.Tensor]:
    """``context (B, k, 3, H, W) -> {tgt: D_{t+tgt} (B, 1, H, W)}``, every state from one forward
    pass: the full-resolution heads as depth in ``[min_depth, max_depth]`` (the thesis's evaluation
    range, 0.5 .. 100)."""
    device = next(model.parameters()).device
    with torch.no_grad():
        return {t: model.to_depth(d[0].float(), min_depth) for t, d in model(frames.to(device)).items()}


def stdepth_predictor(model: STDepthFormer, target: int, min_depth: float):
    """``context -> D_{t+target}`` of :func:`predict_states`."""
    if target not in model.targets:
        raise ValueError(f"this STDepthFormer outputs the states {model.targets}, not {target}")

    def predict(frames: torch.Tensor) -> torch.Tensor:
        return predict_states(model, frames, min_depth)[target]

    return predict
