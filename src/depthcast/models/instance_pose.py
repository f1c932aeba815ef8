"""The heads of the chapter-4 model on the feature pyramid: instance pose, ego pose, depth.

Thesis ch4 "Method": the pyramid features ``P_4 .. P_32`` of the target ``I_t`` and the sources
``I_{t-1}, I_{t+1}`` feed

- :class:`InstancePoseHead` ("Instance pose head"): ROI Align (14x14) of each proposal's box in
  the target *and* every source frame, ``Linear: R^{B x (s+1) x N x C x 14 x 14} -> R^{B x (s+1)N x d}``,
  a transformer encoder over the ``(s+1)N`` tokens (matching proposals across time), a decoder
  whose queries are the ``N`` target tokens (aggregating the matched motion and the objects'
  interactions), and a linear layer giving ``B x N x s x 6`` axis-angle + translation;
- :class:`EgoPoseHead` ("Ego-pose branch"): four 3x3 convolutions ``256, 256, 256, 6 s`` on the
  concatenated ``P_4`` features of target and sources;
- :class:`DepthHead` ("Depth branch"): the Monodepth2-style multi-scale sigmoid decoder with skip
  connections from the pyramid, ``D = 1 / (a sigma + b)`` by
  :func:`~depthcast.models.depth_decoder.sigmoid_to_depth`.

Pose vectors are scaled by :data:`~depthcast.models.pose.POSE_SCALE` (0.01) so that the initial
motions are near the identity, as in the ego PoseNet.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn
from torchvision.ops import MultiScaleRoIAlign

from depthcast.geometry import pose_vec_to_matrix
from depthcast.models.depth_decoder import DepthDecoder
from depthcast.models.fpn import PYRAMID_STRIDES
from depthcast.models.pose import POSE_SCALE


def pose_vectors_to_matrices(vec: torch.Tensor) -> torch.Tensor:
    """``(..., 6)`` axis-angle + translation -> ``(..., 4, 4)`` ``[R | t]`` (no inversion)."""
    return pose_vec_to_matrix(vec[..., :3], vec[..., 3:])


# --------------------------------------------------------------------------------- instance poses
@dataclass(frozen=True)
class InstancePoseOptions:
    """Instance pose head (cpu / paper): tokens ``d_model`` 128 / 512, 14x14 ROIs in both."""

    roi_size: int = 14
    sampling_ratio: int = 2
    d_model: int = 128                  # thesis 512
    heads: int = 4                      # thesis: not stated; 8 for 512-d
    encoder_layers: int = 2             # thesis: not stated
    decoder_layers: int = 2
    ffn: int = 256                      # feed-forward width (Vaswani: 4 d_model)
    dropout: float = 0.0
    box_embedding: bool = True          # add an embedding of the normalised box (not in the thesis)


class InstancePoseHead(nn.Module):
    """Per-instance 6-DoF motion from ROI-pooled pyramid features of target and sources.

    ``forward(target, sources, boxes, valid, image_size)``:

    - ``target``: pyramid ``[P4, P8, P16, P32]`` of ``I_t``, each ``(B, C, h_l, w_l)``;
    - ``sources``: one pyramid per source frame, same shapes;
    - ``boxes``: ``(B, N, 4)`` proposals ``(x1, y1, x2, y2)`` in input-image pixels (the target's
      instances after NMS; the same box pools every frame, the attention does the matching);
    - ``valid``: ``(B, N)`` bool, False on padding;
    - ``image_size``: ``(H, W)`` of the input images.

    Returns ``(B, N, s, 6)`` pose vectors ``(axis-angle, translation)`` of ``T_o^i`` per source,
    zero (identity) on padded instances. Each ROI is pooled from the pyramid level its size maps
    to (FPN's rule, ``torchvision.ops.MultiScaleRoIAlign``). Frame tokens carry a learned frame
    embedding (which source a token comes from); there is no positional encoding over instances,
    so the head is permutation-equivariant in the instances.
    """

    def __init__(self, channels: int, num_sources: int = 2, options: InstancePoseOptions = InstancePoseOptions()):
        super().__init__()
        o = self.options = options
        self.num_sources = num_sources
        self.names = [f"p{s}" for s in PYRAMID_STRIDES]
        self.roi = MultiScaleRoIAlign(self.names, output_size=o.roi_size, sampling_ratio=o.sampling_ratio)
        self.project = nn.Linear(channels * o.roi_size * o.roi_size, o.d_model)  # "linear projection"
        self.frame_embedding = nn.Parameter(torch.zeros(num_sources + 1, o.d_model))
        nn.init.normal_(self.frame_embedding, std=0.02)
        self.box_embed = nn.Linear(4, o.d_model) if o.box_embedding else None
        # pre-norm layers leave their residual stream unnormalised: the final LayerNorms keep the
        # memory and the decoded tokens at unit scale (without them the pose outputs grew 30-fold
        # within 25 steps of training and the instance warps ran the objects out of the image)
        self.encoder = nn.TransformerEncoder(
            nn.TransformerEncoderLayer(o.d_model, o.heads, o.ffn, o.dropout, batch_first=True, norm_first=True),
            o.encoder_layers, norm=nn.LayerNorm(o.d_model), enable_nested_tensor=False)
        self.decoder = nn.TransformerDecoder(
            nn.TransformerDecoderLayer(o.d_model, o.heads, o.ffn, o.dropout, batch_first=True, norm_first=True),
            o.decoder_layers, norm=nn.LayerNorm(o.d_model))
        self.out = nn.Linear(o.d_model, 6 * num_sources)

    def forward(self, target: Sequence[torch.Tensor], sources: Sequence[Sequence[torch.Tensor]],
                boxes: torch.Tensor, valid: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
        S = len(sources)
        if S != self.num_sources:
            raise ValueError(f"head built for {self.num_sources} sources, got {S}")
        B, N = boxes.shape[:2]
        if boxes.shape != (B, N, 4) or valid.shape != (B, N):
            raise ValueError(f"boxes must be (B, N, 4) and valid (B, N), got {tuple(boxes.shape)}, "
                             f"{tuple(valid.shape)}")
        if N == 0:
            # one padded instance keeps every parameter in the graph (zero gradients): DDP without
            # find_unused_parameters requires it when a batch has no instance
            pad_box = boxes.new_zeros(B, 1, 4)
            return self(target, sources, pad_box, valid.new_zeros(B, 1), image_size)[:, :0]
        H, W = image_size
        # padded boxes get a harmless 1-pixel box: they are pooled but never attended to
        dummy = boxes.new_tensor([0.0, 0.0, 1.0, 1.0])
        boxes = torch.where(valid[..., None], boxes, dummy).float()
        # all (s + 1) frames in one ROI call: frame-major batch of B (s + 1) images
        frames = [target, *sources]
        feats = {name: torch.cat([f[level] for f in frames]) for level, name in enumerate(self.names)}
        box_list = [boxes[b] for _ in frames for b in range(B)]
        pooled = self.roi(feats, box_list, [(H, W)] * (B * (S + 1)))           # (F B N, C, r, r)
        tokens = self.project(pooled.flatten(1)).view(S + 1, B, N, -1).transpose(0, 1)  # (B, s+1, N, d)
        tokens = tokens + self.frame_embedding[None, :, None]
        if self.box_embed is not None:
            scale = boxes.new_tensor([1.0 / W, 1.0 / H, 1.0 / W, 1.0 / H])
            tokens = tokens + self.box_embed(boxes * scale)[:, None]
        # key padding: True = ignore. An image without any valid instance would mask every key
        # (NaN softmax); it attends to its padding instead and its output is zeroed below.
        pad = ~valid
        pad = pad & valid.any(dim=1, keepdim=True)
        memory = self.encoder(tokens.flatten(1, 2), src_key_padding_mask=pad.repeat(1, S + 1))
        query = tokens[:, 0]                                                    # the N target tokens
        decoded = self.decoder(query, memory, tgt_key_padding_mask=pad, memory_key_padding_mask=pad.repeat(1, S + 1))
        vec = self.out(decoded).view(B, N, S, 6) * POSE_SCALE
        return vec * valid[..., None, None].to(vec.dtype)


# -------------------------------------------------------------------------------------- ego pose
class EgoPoseHead(nn.Module):
    """Dominant (camera) motion from one pyramid level of target and sources (thesis: ``P_4``).

    Four 3x3 convolutions with ``width, width, width, 6 s`` outputs (thesis: 256), ReLU between,
    spatial mean. ``forward(target_level, source_levels)`` with ``(B, C, h, w)`` maps returns
    ``(B, s, 6)`` axis-angle + translation of ``T_s_t`` (target camera to source camera) per
    source, in the order the sources are given: the frame order is fixed in the input channels,
    so no inversion by temporal order is needed.
    """

    def __init__(self, channels: int, num_sources: int = 2, width: int = 256):
        super().__init__()
        self.num_sources = num_sources
        c_in = channels * (num_sources + 1)
        self.net = nn.Sequential(
            nn.Conv2d(c_in, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, 6 * num_sources, 3, padding=1),
        )

    def forward(self, target: torch.Tensor, sources: Sequence[torch.Tensor]) -> torch.Tensor:
        if len(sources) != self.num_sources:
            raise ValueError(f"head built for {self.num_sources} sources, got {len(sources)}")
        out = self.net(torch.cat([target, *sources], dim=1)).mean(dim=(2, 3)) * POSE_SCALE
        return out.view(-1, self.num_sources, 6)


# ----------------------------------------------------------------------------------------- depth
class DepthHead(nn.Module):
    """Multi-scale sigmoid depth from the target's ``stem`` (stride 2) and pyramid (strides 4..32).

    :class:`~depthcast.models.depth_decoder.DepthDecoder` over ``[stem, P4, P8, P16, P32]``:
    ``forward(stem, pyramid)`` returns ``scales`` maps ``(B, 1, H / 2^l, W / 2^l)``, full
    resolution first; depth is ``sigmoid_to_depth(sigma, min, max)`` (thesis: 0.5..100 units
    in the text, the core's ``min_depth/max_depth`` here).
    """

    def __init__(self, stem_channels: int, channels: int, decoder_channels: Sequence[int] = (16, 32, 64, 128, 256),
                 scales: int = 4):
        super().__init__()
        self.decoder = DepthDecoder((stem_channels, channels, channels, channels, channels), decoder_channels,
                                    scales=scales)

    def forward(self, stem: torch.Tensor, pyramid: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        return self.decoder([stem, *pyramid])
