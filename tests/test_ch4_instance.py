"""Chapter 4 building blocks: pyramid, instance/ego/depth heads, the instance-aware model and its
ablations, the Insta-DM- and ManyDepth-style baselines, and the Mask R-CNN segmenter.

Tiny timm test backbones (``test_efficientnet``, ``test_resnet``) and small images keep the file
fast on one thread; known answers where there are any (cost volume, consistency mask, adaptive
bins, matching, mask AP/PQ, label decoding).
"""

import dataclasses

import numpy as np
import pytest
import torch

from depthcast.config import preset
from depthcast.experiments.ch4_instance import ConfigurationError, ours_options
from depthcast.experiments.ch4_segmenter import collate, decode_instances, loss_fn
from depthcast.geometry import instance_warp, inverse_warp
from depthcast.geometry.warp import sample_image
from depthcast.models.fpn import FeaturePyramid, FPNOptions
from depthcast.models.insta_dm import InstaDMModel, InstaDMOptions, gather_matched, match_instances
from depthcast.models.instance_depth import (InstanceDepthModel, InstanceDepthOptions, mask_boxes, pad_instances,
                                             warp_masks)
from depthcast.models.instance_pose import (DepthHead, EgoPoseHead, InstancePoseHead, InstancePoseOptions,
                                            pose_vectors_to_matrices)
from depthcast.models.instance_segmenter import (SegmenterOptions, build_segmenter, disjoint_masks, evaluate_masks,
                                                 predict)
from depthcast.models.manydepth import (AdaptiveDepthBins, ManyDepthModel, ManyDepthOptions, consistency_mask,
                                        cost_volume, depth_bins, lowest_cost_depth)

torch.set_num_threads(1)

TINY = FPNOptions(backbone="test_efficientnet", channels=16)
TINY_INST = InstancePoseOptions(d_model=32, heads=4, encoder_layers=1, decoder_layers=1, ffn=64)
H, W = 64, 96


def tiny_options(**kw) -> InstanceDepthOptions:
    return InstanceDepthOptions(fpn=TINY, ego_width=16, instance=TINY_INST, decoder_channels=(8, 8, 16, 16, 32),
                                **kw)


def K_for(B, h=H, w=W):
    return torch.tensor([[0.58 * w, 0, (w - 1) / 2], [0, 1.92 * h, (h - 1) / 2], [0, 0, 1]]).expand(B, 3, 3)


def boxes_and_valid(B, N, seed=0):
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(B, N, 2, generator=g) * torch.tensor([W - 20.0, H - 20.0])
    wh = 4 + torch.rand(B, N, 2, generator=g) * 16
    return torch.cat([xy, xy + wh], -1), torch.ones(B, N, dtype=torch.bool)


# --------------------------------------------------------------------------------------- pyramid
@pytest.mark.parametrize("B", [1, 3])
def test_pyramid_levels_have_strides_4_to_32(B):
    fpn = FeaturePyramid(TINY).eval()
    stem, pyr = fpn(torch.rand(B, 3, H, W))
    assert stem.shape == (B, fpn.stem_channels, H // 2, W // 2)
    assert [tuple(p.shape) for p in pyr] == [(B, 16, H // s, W // s) for s in (4, 8, 16, 32)]


def test_pyramid_is_bidirectional():
    """Top-down: the finest level depends on the coarsest input; bottom-up: the coarsest on the finest."""
    fpn = FeaturePyramid(dataclasses.replace(TINY, repeats=1)).eval()
    feats = [torch.randn(1, c, H // s, W // s, requires_grad=True)
             for c, s in zip([fpn.backbone.channels[i] for i in (1, 2, 3, 4)], (4, 8, 16, 32))]
    out = fpn.fpn(feats)
    g_fine_from_coarse = torch.autograd.grad(out[0].sum(), feats[3], retain_graph=True)[0]
    g_coarse_from_fine = torch.autograd.grad(out[3].sum(), feats[0])[0]
    assert g_fine_from_coarse.abs().sum() > 0 and g_coarse_from_fine.abs().sum() > 0


def test_pyramid_rejects_a_backbone_without_stride_2():
    with pytest.raises(ValueError, match="strides"):
        FeaturePyramid(FPNOptions(backbone="test_convnext", channels=8))


# ----------------------------------------------------------------------------------------- heads
def _pyramids(B, S, C=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    make = lambda: [torch.randn(B, C, H // s, W // s, generator=g) for s in (4, 8, 16, 32)]  # noqa: E731
    return make(), [make() for _ in range(S)]


@pytest.mark.parametrize("B,N", [(1, 0), (2, 0), (1, 3), (2, 5)])
def test_instance_pose_head_shapes(B, N):
    head = InstancePoseHead(16, num_sources=2, options=TINY_INST).eval()
    tgt, src = _pyramids(B, 2)
    boxes, valid = boxes_and_valid(B, N)
    out = head(tgt, src, boxes, valid, (H, W))
    assert out.shape == (B, N, 2, 6) and torch.isfinite(out).all()


def test_instance_pose_head_is_permutation_equivariant_and_ignores_padding():
    torch.manual_seed(0)
    head = InstancePoseHead(16, num_sources=2, options=TINY_INST).eval()
    tgt, src = _pyramids(2, 2)
    boxes, valid = boxes_and_valid(2, 6)
    valid[1, 4:] = False                                    # image 1 has 4 instances and 2 padded
    with torch.no_grad():
        out = head(tgt, src, boxes, valid, (H, W))
        perm = torch.tensor([3, 0, 5, 1, 2, 4])
        out_p = head(tgt, src, boxes[:, perm], valid[:, perm], (H, W))
        torch.testing.assert_close(out_p, out[:, perm], atol=1e-5, rtol=1e-4)
        assert out[1, 4:].abs().max() == 0                   # padding: zero vector = identity pose
        moved = boxes.clone()
        moved[1, 4:] = torch.tensor([1.0, 2.0, 30.0, 40.0])  # what the padded boxes hold is irrelevant
        torch.testing.assert_close(head(tgt, src, moved, valid, (H, W)), out)
        assert out[0].abs().max() > 0
    # an image without any valid instance yields zeros, not NaNs
    valid[0] = False
    with torch.no_grad():
        out0 = head(tgt, src, boxes, valid, (H, W))
    assert torch.isfinite(out0).all() and out0[0].abs().max() == 0


def test_instance_pose_head_sees_the_source_frames():
    head = InstancePoseHead(16, num_sources=2, options=TINY_INST).eval()
    tgt, src = _pyramids(1, 2)
    boxes, valid = boxes_and_valid(1, 2)
    with torch.no_grad():
        a = head(tgt, src, boxes, valid, (H, W))
        b = head(tgt, [src[0], [p + 1.0 for p in src[1]]], boxes, valid, (H, W))
    assert (a - b).abs().max() > 0


@pytest.mark.parametrize("B", [1, 2])
def test_ego_and_depth_heads(B):
    tgt, src = _pyramids(B, 2)
    ego = EgoPoseHead(16, num_sources=2, width=8)
    assert ego(tgt[0], [s[0] for s in src]).shape == (B, 2, 6)
    depth = DepthHead(12, 16, (4, 4, 8, 8, 8), scales=4)
    outs = depth(torch.randn(B, 12, H // 2, W // 2), tgt)
    assert [tuple(o.shape) for o in outs] == [(B, 1, H // 2 ** s, W // 2 ** s) for s in range(4)]
    assert all(((o > 0) & (o < 1)).all() for o in outs)


# -------------------------------------------------------------------------- the instance model
def test_pad_instances_variable_counts_and_truncation():
    m0 = torch.zeros(0, 8, 10, dtype=torch.bool)
    m2 = torch.zeros(2, 8, 10, dtype=torch.bool)
    m2[0, 1:3, 2:5] = True                       # area 6
    m2[1, 4:8, 0:10] = True                      # area 40
    masks, boxes, valid = pad_instances([m0, m2], n_max=4)
    assert masks.shape == (2, 2, 8, 10) and valid.tolist() == [[False, False], [True, True]]
    assert boxes[1].tolist() == [[2, 1, 5, 3], [0, 4, 10, 8]]  # pixel edges: x2 = last column + 1
    masks, boxes, valid = pad_instances([m2], n_max=1)        # keeps the largest
    assert boxes.tolist() == [[[0, 4, 10, 8]]]
    masks, boxes, valid = pad_instances([m0, m0], n_max=4)
    assert masks.shape == (2, 0, 8, 10) and boxes.shape == (2, 0, 4)
    assert mask_boxes(m0).shape == (0, 4)


def test_warp_masks_are_disjoint_and_drop_padding():
    m = torch.zeros(1, 3, 4, 4, dtype=torch.bool)
    m[0, 0, :2] = True
    m[0, 1, 1:3] = True                          # overlaps instance 0 on row 1
    m[0, 2] = True                               # padding
    out = warp_masks(m, torch.tensor([[True, True, False]]))
    assert out.sum(1).max() == 1 and out[0, 1, 1].sum() == 0 and out[0, 1, 2].sum() == 4 and out[0, 2].sum() == 0


@pytest.mark.parametrize("B,N", [(1, 0), (2, 3)])
def test_instance_depth_model_outputs_feed_instance_warp(B, N):
    model = InstanceDepthModel(tiny_options()).eval()
    target, sources = torch.rand(B, 3, H, W), torch.rand(B, 2, 3, H, W)
    boxes, valid = boxes_and_valid(B, N)
    if N:
        valid[-1, -1] = False
    with torch.no_grad():
        out = model(target, sources, boxes, valid)
    assert [tuple(d.shape) for d in out.depths] == [(B, 1, H // 2 ** s, W // 2 ** s) for s in range(4)]
    assert out.ego_poses.shape == (B, 2, 4, 4) and out.instance_poses.shape == (B, N, 2, 4, 4)
    assert all(((d >= 0.1 - 1e-5) & (d <= 100 + 1e-3)).all() for d in out.depths)
    if N:
        torch.testing.assert_close(out.instance_poses[-1, -1], torch.eye(4).expand(2, 4, 4))
    masks = torch.zeros(B, N, H, W)
    for k in range(2):
        warped, ok = instance_warp(sources[:, k], out.depths[0], out.ego_poses[:, k], K_for(B), masks,
                                   out.instance_poses[:, :, k])
        assert warped.shape == (B, 3, H, W) and ok.shape == (B, 1, H, W)
    with torch.no_grad():
        assert [tuple(d.shape) for d in model.depth_outputs(target)] == [tuple(d.shape) for d in out.disps]


def _study_with_tiny_base():
    """The cpu preset's chapter 4 with the tiny base model, A1's pyramid a test ResNet, A7's a test BYOBNet."""
    ch4 = preset("cpu").ch4
    base = dataclasses.asdict(tiny_options())
    base["fpn"], base["pose_fpn"] = dict(base["fpn"]), None
    base["decoder_channels"] = list(base["decoder_channels"])
    inst = ch4.instance.model_copy(update=dict(ours=base, resnet_fpn=dict(backbone="test_resnet"),
                                               larger_fpn=dict(backbone="test_byobnet")))
    return ch4.model_copy(update=dict(instance=inst))


@pytest.mark.parametrize("name", ["ours", "A1", "A2", "A3", "A4", "A5", "A6", "A7"])
def test_every_ablation_builds_and_runs(name):
    opts = ours_options(_study_with_tiny_base(), name)
    model = InstanceDepthModel(opts).eval()
    boxes, valid = boxes_and_valid(1, 2)
    with torch.no_grad():
        out = model(torch.rand(1, 3, H, W), torch.rand(1, 2, 3, H, W), boxes, valid)
    assert out.instance_poses.shape == (1, 2, 2, 4, 4)
    assert (model.pose_fpn is None) == opts.shared_backbone and (model.instance_head is None) == (not opts.piecewise)
    if not opts.piecewise:  # rigid-scene variants: identity instance poses, i.e. inverse_warp
        torch.testing.assert_close(out.instance_poses, torch.eye(4).expand(1, 2, 2, 4, 4))
    expected = {"A1": "test_resnet", "A7": "test_byobnet", "ours": "test_byobnet"}.get(name, "test_efficientnet")
    assert model.depth_fpn.options.backbone == expected
    assert {"A1": 32, "A2": 16, "A3": 8}.get(name, 4) == opts.ego_level
    assert opts.shared_backbone == (name in ("A5", "A6", "A7", "ours"))
    assert opts.piecewise == (name in ("A6", "A7", "ours"))


def test_an_unknown_or_non_instance_variant_is_refused():
    ch4 = _study_with_tiny_base()
    with pytest.raises(ConfigurationError, match="unknown chapter-4 instance-study model 'A8'.*ch4.variants"):
        ours_options(ch4, "A8")
    with pytest.raises(ConfigurationError, match="ch4.variants.insta_dm is of family insta_dm, not instance_depth"):
        ours_options(ch4, "insta_dm")


def test_options_from_mapping():
    o = InstanceDepthOptions.from_mapping({"fpn": {"backbone": "test_efficientnet", "channels": 16}, "ego_level": 8,
                                           "instance": {"d_model": 32}, "decoder_channels": [8, 8, 16, 16, 32]})
    assert o.fpn.channels == 16 and o.instance.d_model == 32 and o.decoder_channels == (8, 8, 16, 16, 32)
    with pytest.raises(ValueError, match="unknown"):
        InstanceDepthOptions.from_mapping({"ego_levle": 4})
    with pytest.raises(ValueError, match="pyramid level"):
        InstanceDepthModel(tiny_options(ego_level=2))


def test_instance_model_trains_end_to_end():
    """Gradients reach the depth head, the ego head and the instance head through instance_warp."""
    torch.manual_seed(0)
    model = InstanceDepthModel(tiny_options())
    target, sources = torch.rand(1, 3, H, W), torch.rand(1, 2, 3, H, W)
    m = torch.zeros(1, 1, H, W, dtype=torch.bool)
    m[0, 0, 20:40, 30:60] = True
    masks, boxes, valid = pad_instances([m[0]], 4)
    out = model(target, sources, boxes, valid)
    warped, _ = instance_warp(sources[:, 0], out.depths[0], out.ego_poses[:, 0], K_for(1), warp_masks(masks, valid),
                              out.instance_poses[:, :, 0])
    (warped - target).abs().mean().backward()
    for part in (model.depth_head, model.ego_head, model.instance_head):
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in part.parameters())


def test_instance_pose_head_learns_a_known_object_motion():
    """Known answer through eq:iros_warping: a textured object patch at 5 m moves 0.4 m sideways (ego
    static); fitting the pyramid + instance head to the photometric error on the object recovers
    the motion of the object's points (axis-angle and translation trade off on a fronto-parallel
    patch, so the displacement of its centre is what is checked)."""
    torch.manual_seed(0)
    h, w = 32, 64
    src = torch.nn.functional.avg_pool2d(torch.rand(1, 3, h + 4, w + 4), 5, 1)   # smooth texture
    depth, K, ego = torch.full((1, 1, h, w), 5.0), K_for(1, h, w), torch.eye(4)[None]
    mask = torch.zeros(1, 1, h, w, dtype=torch.bool)
    mask[0, 0, 8:24, 16:44] = True
    T_true = torch.eye(4)
    T_true[0, 3] = 0.4
    target, _ = instance_warp(src, depth, ego, K, mask.float(), T_true[None, None])
    masks, boxes, valid = pad_instances([mask[0]], 4)
    fpn, head = FeaturePyramid(TINY), InstancePoseHead(16, 1, TINY_INST)
    opt = torch.optim.Adam([*fpn.parameters(), *head.parameters()], lr=1e-2)
    errors = []
    for _ in range(60):
        vec = head(fpn(target)[1], [fpn(src)[1]], boxes, valid, (h, w))
        T = pose_vectors_to_matrices(vec)[:, :, 0]
        warped, _ = instance_warp(src, depth, ego, K, warp_masks(masks, valid), T)
        err = ((warped - target).abs().mean(1, keepdim=True) * mask).sum() / mask.sum()
        opt.zero_grad()
        err.backward()
        opt.step()
        errors.append(float(err.detach()))
    centre = torch.linalg.inv(K[0]) @ torch.tensor([29.5, 15.5, 1.0]) * 5.0
    moved = (T[0, 0, :3, :3] @ centre + T[0, 0, :3, 3] - centre).detach()
    assert errors[-1] < 0.25 * errors[0]
    assert abs(float(moved[0]) - 0.4) < 0.08 and moved[1:].abs().max() < 0.05, moved


# --------------------------------------------------------------------------------- ManyDepth
def test_cost_volume_minimum_at_the_plane_depth():
    """A fronto-parallel plane at Z0 seen after a sideways translation t: the target is the source
    shifted by fx t / Z0 pixels, and the cost volume's arg-min is the bin at Z0."""
    torch.manual_seed(0)
    B, C, h, w = 2, 8, 12, 40
    fx, Z0, tx = 16.0, 4.0, 1.0                                  # shift 4 px
    K = torch.tensor([[fx, 0, (w - 1) / 2], [0, fx, (h - 1) / 2], [0, 0, 1]])
    source = torch.rand(B, 1, C, h, w)
    u, v = torch.meshgrid(torch.arange(w) + fx * tx / Z0, torch.arange(h).float(), indexing="xy")
    target = sample_image(source[:, 0], torch.stack([u, v], -1)[None].expand(B, h, w, 2))
    T = torch.eye(4).repeat(B, 1, 1, 1)
    T[..., 0, 3] = tx
    bins = depth_bins(2.0, 8.0, 13)                              # step 0.5, bin 4 = 4.0 m
    cost, seen = cost_volume(target, source, K, T, bins)
    assert cost.shape == (B, 13, h, w)
    d = lowest_cost_depth(cost, bins)
    inside = slice(0, w - 4)                                     # columns whose match is in the source
    assert torch.all(d[..., inside] == Z0)
    assert torch.allclose(cost[:, 4, :, inside], torch.zeros(()), atol=1e-5)
    # the last columns land outside the source at Z0: unseen there, and filled with the max cost
    assert seen[:, 4, :, -1].sum() == 0 and torch.all(cost[:, 4, :, -1] >= cost[:, :, :, -1].amin(1))


def test_depth_bins():
    assert torch.allclose(depth_bins(1, 3, 3), torch.tensor([1.0, 2.0, 3.0]))
    inv = depth_bins(1, 4, 3, "inverse")
    assert torch.allclose(1 / inv, torch.tensor([1.0, 0.625, 0.25]))


def test_consistency_mask_known_answer():
    mono = torch.full((1, 1, 2, 4), 10.0)
    matching = torch.tensor([[[[25.0, 15.0], [4.0, 6.0]]]])      # 1/2 resolution, nearest-upsampled
    mask = consistency_mask(mono, matching)
    # 25 vs 10: (25-10)/10 = 1.5 >= 1 -> disagree; 15: agree; 4: (10-4)/4 = 1.5 -> disagree; 6: 0.67 -> agree
    assert mask.shape == (1, 1, 2, 4)
    assert mask[0, 0].tolist() == [[True, True, False, False], [True, True, False, False]]
    assert not consistency_mask(mono, mono).any()


def test_adaptive_bins_track_the_teacher():
    bins = AdaptiveDepthBins(5, init_min=0.1, init_max=10.0, momentum=0.0)
    depth = torch.stack([torch.linspace(2, 20, 16).view(1, 4, 4), torch.linspace(4, 40, 16).view(1, 4, 4)])
    bins.update(depth)
    assert float(bins.d_min) == pytest.approx(0.9 * 3.0) and float(bins.d_max) == pytest.approx(1.1 * 30.0)
    slow = AdaptiveDepthBins(5, init_min=1.0, init_max=10.0, momentum=0.99)
    slow.update(depth)
    assert float(slow.d_max) == pytest.approx(0.99 * 10 + 0.01 * 33.0)
    assert slow.bins().shape == (5,)


@pytest.mark.parametrize("B", [1, 2])
def test_manydepth_model_shapes(B):
    opts = ManyDepthOptions(encoder="test_resnet", pose_encoder="test_resnet", num_bins=8,
                            decoder_channels=(8, 8, 16, 16, 32))
    model = ManyDepthModel(opts).train()
    out = model(torch.rand(B, 3, H, W), torch.rand(B, 2, 3, H, W), K_for(B))
    assert [tuple(d.shape) for d in out.multi_disps] == [(B, 1, H // 2 ** s, W // 2 ** s) for s in range(4)]
    assert len(out.mono_disps) == 4 and out.poses.shape == (B, 2, 4, 4)
    assert out.cost.shape == (B, 8, H // 4, W // 4) and out.matching_depth.shape == (B, 1, H // 4, W // 4)
    assert out.inconsistent.shape == (B, 1, H, W) and out.inconsistent.dtype == torch.bool
    assert float(model.bins.d_max) != 10.0                       # updated in training mode


# -------------------------------------------------------------------------------- Insta-DM
def test_match_instances_by_iou():
    t = torch.zeros(1, 3, 8, 8)
    s = torch.zeros(1, 2, 8, 8)
    t[0, 0, :4, :4] = 1
    t[0, 1, 4:, 4:] = 1
    t[0, 2, :2, 6:] = 1                          # no counterpart
    s[0, 0, 4:, 5:] = 1                          # matches target 1
    s[0, 1, :4, 1:4] = 1                         # matches target 0
    match = match_instances(t, s, torch.ones(1, 3, dtype=torch.bool), torch.ones(1, 2, dtype=torch.bool))
    assert match.tolist() == [[1, 0, -1]]
    g, ok = gather_matched(s, match)
    assert ok.tolist() == [[True, True, False]] and torch.equal(g[0, 0], s[0, 1]) and g[0, 2].sum() == 0


@pytest.mark.parametrize("N", [0, 2])
def test_insta_dm_model(N):
    opts = InstaDMOptions(encoder="test_resnet", pose_encoder="test_resnet", object_encoder="test_resnet",
                          decoder_channels=(8, 8, 16, 16, 32))
    model = InstaDMModel(opts).eval()
    B = 2
    tm = torch.zeros(B, N, H, W)
    if N:
        tm[:, 0, 10:30, 10:40] = 1
        tm[:, 1, 30:50, 50:80] = 1
    sm = torch.stack([tm, tm], 1)
    valid = torch.ones(B, 2, N, dtype=torch.bool)
    if N:
        valid[1, 1, 1] = False                   # unmatched in source 1 of image 1
    with torch.no_grad():
        out = model(torch.rand(B, 3, H, W), torch.rand(B, 2, 3, H, W), K_for(B), tm, sm, valid)
    assert out.ego_poses.shape == (B, 2, 4, 4) and out.instance_poses.shape == (B, N, 2, 4, 4)
    assert out.valid.shape == (B, N, 2)
    if N:
        torch.testing.assert_close(out.instance_poses[1, 1, 1], torch.eye(4))
        assert (out.instance_poses[0, 0, 0] - torch.eye(4)).abs().max() > 0
        R = out.instance_poses[..., :3, :3]
        torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-5, rtol=0)


def test_instance_warp_identity_object_pose_is_inverse_warp():
    """What the baselines and the model rely on: padded/invalid instances (identity) change nothing."""
    src, depth = torch.rand(1, 3, H, W), torch.full((1, 1, H, W), 5.0)
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = 0.2
    masks = torch.zeros(1, 2, H, W)
    masks[0, 0, 10:20, 10:20] = 1
    a, _ = instance_warp(src, depth, T, K_for(1), masks, torch.eye(4).expand(1, 2, 4, 4))
    b, _ = inverse_warp(src, depth, T, K_for(1))
    torch.testing.assert_close(a, b)


# -------------------------------------------------------------------------------- segmenter
def test_decode_instances_merges_a_cyclist_and_maps_classes():
    ids = np.full((6, 8), 7, np.int64)           # road labelId
    ids[0:2, 0:3] = 26 * 1000 + 4                # car, track 4
    ids[2:4, 0:2] = 25 * 1000 + 9                # rider of track 9
    ids[4:6, 0:2] = 33 * 1000 + 9                # its bicycle
    ids[0, 7] = 24 * 1000 + 11                   # a 1-pixel pedestrian (below min_area)
    ids[3:6, 5:8] = 28 * 1000 + 12               # bus -> car
    objects = {4: {"class": "car"}, 9: {"class": "rider"}, 11: {"class": "person"}, 12: {"class": "bus"}}
    from depthcast.models.instance_segmenter import DEFAULT_CLASS_MAP
    masks, labels, tracks = decode_instances(ids, objects, DEFAULT_CLASS_MAP, min_area=2)
    assert tracks.tolist() == [4, 9, 12] and labels.tolist() == [1, 3, 1]
    assert masks[1].sum() == 8 and masks.shape == (3, 6, 8)
    masks, labels, tracks = decode_instances(ids, objects, DEFAULT_CLASS_MAP, size=(3, 4), min_area=1)
    assert masks.shape[1:] == (3, 4)


def test_evaluate_masks_known_answers():
    gt_m = torch.zeros(2, 8, 8, dtype=torch.bool)
    gt_m[0, :4, :4] = True
    gt_m[1, 4:, 4:] = True
    gts = [{"masks": gt_m, "labels": torch.tensor([1, 2])}]
    perfect = [{"masks": gt_m, "labels": torch.tensor([1, 2]), "scores": torch.tensor([0.9, 0.8])}]
    q = evaluate_masks(perfect, gts)
    assert q["map50"] == pytest.approx(1.0) and q["pq"] == pytest.approx(1.0) and q["sq"] == pytest.approx(1.0)
    assert np.isnan(q["per_class"]["cyclist"]["ap50"])
    # class 1: a higher-scored false positive before the true positive -> AP 0.5; PQ: TP 1, FP 1 -> 2/3
    fp = torch.zeros(1, 8, 8, dtype=torch.bool)
    fp[0, 6:, :2] = True
    preds = [{"masks": torch.cat([fp, gt_m[:1]]), "labels": torch.tensor([1, 1]), "scores": torch.tensor([0.95, 0.9])}]
    q = evaluate_masks(preds, gts)
    car, ped = q["per_class"]["car"], q["per_class"]["pedestrian"]
    assert car["ap50"] == pytest.approx(0.5) and car["pq"] == pytest.approx(1 / 1.5) and car["sq"] == 1.0
    assert ped["ap50"] == 0.0 and ped["pq"] == 0.0 and ped["n_gt"] == 1


def test_disjoint_masks_prefers_higher_scores():
    m = torch.zeros(2, 4, 4, dtype=torch.bool)
    m[0, :3] = True
    m[1, 1:] = True
    out = disjoint_masks(m, torch.tensor([0.2, 0.9]))
    assert out[1].sum() == 12 and out[0].sum() == 4 and (out.sum(0) <= 1).all()


def _toy_detection_batch():
    g = torch.Generator().manual_seed(0)
    images, targets = [], []
    for k in range(2):
        img = torch.rand(3, 64, 64, generator=g) * 0.2
        m = torch.zeros(2, 64, 64, dtype=torch.bool)
        m[0, 8 + 4 * k:30, 6:28] = True
        m[1, 36:56, 30 + 3 * k:60] = True
        img[0][m[0]] = 0.9
        img[2][m[1]] = 0.9
        images.append(img)
        targets.append({"boxes": mask_boxes(m), "labels": torch.tensor([1, 2]), "masks": m.to(torch.uint8)})
    return collate(list(zip(images, targets)))


def test_segmenter_overfits_two_images_and_predicts():
    torch.manual_seed(0)
    opts = SegmenterOptions(backbone="test_efficientnet", fpn_channels=16, representation_size=32,
                            mask_layers=(16, 16), rpn_pre_nms_top_n_train=100, rpn_post_nms_top_n_train=50,
                            rpn_pre_nms_top_n_test=50, rpn_post_nms_top_n_test=20, rpn_batch_size_per_image=64,
                            box_batch_size_per_image=32, detections_per_img=10)
    model = build_segmenter(opts, (64, 64)).train()
    batch = _toy_detection_batch()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(20):
        loss, logs = loss_fn(model, batch)
        assert set(logs) == {"loss_classifier", "loss_box_reg", "loss_mask", "loss_objectness", "loss_rpn_box_reg"}
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-3:]) < 0.6 * losses[0]   # seeds 0-5: 0.33-0.51
    preds = predict(model, torch.stack(batch[0]), score_threshold=0.0)
    assert len(preds) == 2 and model.training                   # predict restores the mode
    for p in preds:
        n = len(p["scores"])
        assert p["masks"].shape == (n, 64, 64) and p["masks"].dtype == torch.bool and p["boxes"].shape == (n, 4)
        assert torch.all(p["scores"][:-1] >= p["scores"][1:])


def test_every_parameter_is_in_the_graph_without_instances():
    """DDP (``fit`` under torchrun) fails on parameters without a gradient: a batch with no instance
    must still reach the instance head / object network, with zero gradients."""
    model = InstanceDepthModel(tiny_options())
    out = model(torch.rand(1, 3, H, W), torch.rand(1, 2, 3, H, W))
    (sum(d.mean() for d in out.depths) + out.ego_poses.sum() + out.instance_vectors.sum()).backward()
    assert all(p.grad is not None for p in model.parameters())
    insta = InstaDMModel(InstaDMOptions(encoder="test_resnet", pose_encoder="test_resnet",
                                        object_encoder="test_resnet", decoder_channels=(8, 8, 16, 16, 32)))
    m = torch.zeros(1, 1, H, W)
    o = insta(torch.rand(1, 3, H, W), torch.rand(1, 2, 3, H, W), K_for(1), m, torch.stack([m, m], 1),
              torch.zeros(1, 2, 1, dtype=torch.bool))
    (o.depths[0].mean() + o.ego_poses.sum() + o.instance_poses.sum()).backward()
    assert all(p.grad is not None for p in insta.object_pose.parameters())


def test_outputs_for_the_geometry_are_float32_under_bf16_autocast():
    model = InstanceDepthModel(tiny_options())
    boxes, valid = boxes_and_valid(1, 2)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(torch.rand(1, 3, H, W), torch.rand(1, 2, 3, H, W), boxes, valid)
    assert out.depths[0].dtype == out.ego_poses.dtype == out.instance_poses.dtype == torch.float32
    assert torch.isfinite(out.instance_poses).all()
