"""The self-supervised objective against known answers: SSIM/L1 by hand, smoothness, the minimum
reprojection and auto-mask on handmade cases, and the photometric loss of GT warps on the
synthetic world (near zero where the scene is rigid; the instance warp fixes moving cars)."""

from __future__ import annotations

import math

import pytest
import torch

from depthcast.data.synth import world as W
from depthcast.geometry import make_se3
from depthcast.losses.photometric import C1, edge_aware_smoothness, photometric_error, ssim_dissimilarity
from depthcast.losses.reprojection import (IDENTITY_TIE_BREAK, ObjectiveOptions, reprojection_term,
                                           self_supervised_loss)
from depthcast.models.depth_decoder import sigmoid_to_depth
from test_synth import warp_previous_into


def test_photometric_error_of_identical_images_is_zero():
    x = torch.rand(2, 3, 8, 12, generator=torch.Generator().manual_seed(0))
    assert photometric_error(x, x).abs().max() < 1e-6


def test_constant_images_give_the_hand_computed_ssim_and_l1():
    a, b = 0.2, 0.6
    x, y = torch.full((1, 3, 5, 5), a), torch.full((1, 3, 5, 5), b)
    # no variance: SSIM = luminance term only, (2ab + C1) / (a^2 + b^2 + C1)
    ssim = (2 * a * b + C1) / (a * a + b * b + C1)
    # (float32 round-off in the variance terms: E[x^2] - mu^2 is not exactly 0)
    torch.testing.assert_close(ssim_dissimilarity(x, y), torch.full_like(x, (1 - ssim) / 2), atol=1e-4, rtol=0)
    want = 0.85 * (1 - ssim) / 2 + 0.15 * abs(a - b)
    torch.testing.assert_close(photometric_error(x, y, alpha=0.15), torch.full((1, 1, 5, 5), want), atol=1e-4, rtol=0)


def test_ssim_sees_structure_that_l1_does_not():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(1, 3, 16, 16, generator=g)
    shifted = x + 0.1                                  # same structure, brighter
    scrambled = x[..., torch.randperm(16, generator=g)]  # same values, structure broken
    assert ssim_dissimilarity(x, shifted.clamp(0, 1)).mean() < ssim_dissimilarity(x, scrambled).mean()


def test_smoothness_is_zero_for_constant_disparity_and_weighs_edges_by_the_image():
    img = torch.zeros(1, 3, 8, 8)
    assert edge_aware_smoothness(torch.full((1, 1, 8, 8), 0.3), img) == 0
    step = torch.ones(1, 1, 8, 8)
    step[..., 4:] = 2.0  # a disparity edge between columns 3 and 4
    flat = edge_aware_smoothness(step, img, normalise=False)
    # one jump of 1 in each of 8 rows, over 8 x 7 horizontal differences; no vertical gradient
    assert flat.item() == pytest.approx(8 / 56)
    edge_img = img.clone()
    edge_img[..., 4:] = 1.0  # the image has an edge at the same place: the penalty shrinks by e^-1
    assert edge_aware_smoothness(step, edge_img, normalise=False).item() == pytest.approx(8 / 56 * math.exp(-1))
    # mean-normalised: scaling the disparity does not change it
    assert edge_aware_smoothness(3 * step, img).item() == pytest.approx(edge_aware_smoothness(step, img).item())


def test_minimum_reprojection_and_auto_mask_by_hand():
    # two pixels, two sources
    reproj = torch.tensor([[0.2, 0.5], [0.4, 0.1]]).reshape(1, 2, 1, 2)  # pixel0: (0.2, 0.4), pixel1: (0.5, 0.1)
    identity = torch.tensor([[0.3, 0.05], [0.3, 0.05]]).reshape(1, 2, 1, 2)  # pixel0: 0.3, pixel1: 0.05
    loss, mu = reprojection_term(reproj, None, True)
    assert loss.item() == pytest.approx((0.2 + 0.1) / 2) and mu.eq(1).all()
    loss, mu = reprojection_term(reproj, identity, True)
    # pixel0: min reproj 0.2 < min identity 0.3 -> kept; pixel1: 0.1 > 0.05 -> masked out
    assert mu.flatten().tolist() == [1.0, 0.0] and loss.item() == pytest.approx(0.2 / 2)
    loss, mu = reprojection_term(reproj, None, False)
    assert loss.item() == pytest.approx((0.2 + 0.4 + 0.5 + 0.1) / 4)
    loss, keep = reprojection_term(reproj, identity, False)
    # per-source masks: pixel0 keeps 0.2 (< 0.3), drops 0.4; pixel1 drops both
    assert loss.item() == pytest.approx(0.2 / 4) and keep.flatten().tolist() == [0.5, 0.0]


def test_sigmoid_to_depth_spans_the_range():
    s = torch.tensor([0.0, 1.0, 0.5])
    d = sigmoid_to_depth(s, 0.1, 100.0)
    torch.testing.assert_close(d[:2], torch.tensor([100.0, 0.1]))
    assert d[2] == pytest.approx(1 / (0.5 * (10 - 0.01) + 0.01))


def _plane_batch(shift_px: float, Z: float = 10.0, H: int = 24, W: int = 48, fx: float = 40.0):
    """A textured fronto-parallel plane; the source is the target moved by ``shift_px`` pixels."""
    g = torch.Generator().manual_seed(3)
    coarse = torch.rand(1, 3, H // 4, W // 2 + 8, generator=g)
    texture = torch.nn.functional.interpolate(coarse, size=(H, W + 32), mode="bilinear", align_corners=True)
    target = texture[..., 8:8 + W]
    k = int(shift_px)
    source = texture[..., 8 + k:8 + k + W]
    K = torch.tensor([[fx, 0, (W - 1) / 2], [0, fx, (H - 1) / 2], [0, 0, 1.0]])[None]
    # a camera translation t_x along x moves the image by fx t_x / Z pixels (source = target shifted)
    T = make_se3(torch.eye(3), torch.tensor([-shift_px * Z / fx, 0.0, 0.0]))[None, None]
    return target, source[:, None], K, T


def test_true_depth_and_pose_make_the_objective_vanish_on_a_plane():
    Z, lo, hi = 10.0, 0.1, 100.0
    target, sources, K, T = _plane_batch(4)
    sigma = (1 / Z - 1 / hi) / (1 / lo - 1 / hi)  # the sigmoid output whose depth is Z
    disps = [torch.full((1, 1, 24 // 2**s, 48 // 2**s), sigma) for s in range(4)]
    opts = ObjectiveOptions(automask=False, smoothness=0.0)
    to_depth = lambda s: sigmoid_to_depth(s, lo, hi)  # noqa: E731
    loss, _ = self_supervised_loss(target, sources, disps, T, K, to_depth, opts)
    # away from the border the reconstruction is exact; the 4 of 48 columns that leave the source
    # image are clamped to its border and cost ~0.03 (0.031 measured); half the depth costs 0.39
    wrong = [torch.full_like(d, (1 / (2 * Z) - 1 / hi) / (1 / lo - 1 / hi)) for d in disps]
    loss_wrong, _ = self_supervised_loss(target, sources, wrong, T, K, to_depth, opts)
    assert loss.item() < 0.04 and loss_wrong.item() > 8 * loss.item()


def test_auto_mask_drops_a_static_camera():
    target, _, K, T = _plane_batch(0)
    sources = target[:, None].clone()  # the camera did not move
    disps = [torch.full((1, 1, 24 // 2**s, 48 // 2**s), 0.5) for s in range(4)]
    _, logs = self_supervised_loss(target, sources, disps, T, K, lambda s: sigmoid_to_depth(s, 0.1, 100), 
                                   ObjectiveOptions())
    assert logs["automask_kept"].item() == 0.0  # identity wins everywhere (ties go to identity)
    assert IDENTITY_TIE_BREAK > 0


@pytest.mark.parametrize("seed", [0, 2])
def test_gt_depth_and_poses_give_a_near_zero_photometric_loss_on_the_synthetic_world(seed):
    world = W.generate_street(seed, 22, style=W.Style(lead_car_probability=1.0))  # with its lead car
    _, _, visible, dynamic, (tgt, warped, rigid) = warp_previous_into(world, 21, images=True)
    pe = photometric_error(tgt, warped)
    pe_rigid = photometric_error(tgt, rigid)
    static = visible & ~dynamic
    # Medians: the means carry occlusion edges and the 3x3 SSIM windows that straddle an object's
    # silhouette (measured: static mean 0.023-0.030, median 0.0012-0.0017 for seeds 0-3).
    assert pe[static].median() < 0.005 and pe[static].mean() < 0.035
    # a moving car: the rigid warp leaves an error there, the per-instance warp with the true
    # object pose removes it (measured medians, seeds 0 / 2: rigid 0.013 / 0.056, instance 0.0004 / 0.0005)
    assert dynamic.sum() > 500
    assert pe[dynamic].median() < 0.005
    assert pe_rigid[dynamic].median() > 10 * pe[dynamic].median()
