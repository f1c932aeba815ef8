"""The shared depth pieces the chapters compose (issue 14): the multi-target objective, Swin
encoders with a stride-driven decoder, ATE, stereo and context snippets, context frames in the
evaluation.

Known answers: two identical targets cost twice one; an identity warp of a textured image costs
~0; a target rendered from its source with a known depth and pose is reconstructed by that pose
and not by the identity; ATE of hand-computed trajectories; the stereo pose is the calib's
baseline (negated by a flip), and warping the right image with the GT depth reconstructs the left.
"""

import numpy as np
import pytest
import torch

from depthcast.data.sequences import CH4, SnippetAugment, SnippetDataset, SnippetError, SnippetSpec, ch6
from depthcast.geometry import inverse_warp
from depthcast.losses.reprojection import (ObjectiveOptions, TargetView, multi_target_loss, self_supervised_loss,
                                           snippet_views)
from depthcast.metrics.pose import compute_ate, relative_poses, snippet_ates, snippet_positions
from depthcast.models.depth_decoder import DepthDecoder, sigmoid_to_depth
from depthcast.models.encoders import Encoder, EncoderError

torch.set_num_threads(1)
H, W = 32, 96
K = torch.tensor([[[50.0, 0.0, (W - 1) / 2], [0.0, 50.0, (H - 1) / 2], [0.0, 0.0, 1.0]]])


def textured(seed=0, b=1):
    """A smooth random texture (SSIM and L1 both see structure)."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(b, 3, H // 4, W // 4, generator=g)
    return torch.nn.functional.interpolate(coarse, size=(H, W), mode="bilinear", align_corners=False)


def disps_for(depth: torch.Tensor, scales=4, lo=0.1, hi=100.0):
    """The sigmoid maps whose depth is ``depth`` (inverse of sigmoid_to_depth), at every scale."""
    sigma = ((1 / depth) - 1 / hi) / (1 / lo - 1 / hi)
    return [torch.nn.functional.interpolate(sigma, scale_factor=0.5 ** s, mode="area") if s else sigma
            for s in range(scales)]


def to_depth(s):
    return sigmoid_to_depth(s, 0.1, 100.0)


def translation(x=0.0, y=0.0, z=0.0):
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([x, y, z])
    return T


# ------------------------------------------------------------------------- multi-target objective
def test_two_identical_targets_cost_twice_one_and_one_target_is_the_single_target_loss():
    torch.manual_seed(0)
    target, source = textured(0), textured(1)
    depth = 5 + torch.rand(1, 1, H, W) * 10
    view = TargetView(target, source[:, None], disps_for(depth), translation(z=0.3)[None, None])
    options = ObjectiveOptions()
    single, single_logs = self_supervised_loss(view.target, view.sources, view.disps, view.T_source_target, K,
                                               to_depth, options)
    one, _ = multi_target_loss([view], K, to_depth, options)
    assert torch.equal(one, single)
    two, logs = multi_target_loss([view, view], K, to_depth, options)
    torch.testing.assert_close(two, 2 * single, rtol=0, atol=0)
    torch.testing.assert_close(logs["photometric"], 2 * single_logs["photometric"])
    torch.testing.assert_close(logs["automask_kept"], single_logs["automask_kept"])
    assert set(logs) == {"photometric", "smoothness", "automask_kept", "loss/0", "loss/1"}


def test_identity_warp_of_a_textured_image_has_no_photometric_error():
    image = textured(3)
    depth = torch.full((1, 1, H, W), 7.0)
    options = ObjectiveOptions(smoothness=0.0, automask=False)
    loss, logs = multi_target_loss([TargetView(image, image[:, None], disps_for(depth), torch.eye(4)[None, None])],
                                   K, to_depth, options)
    assert loss.item() < 1e-5 and logs["photometric"].item() < 1e-5


def test_forecast_view_reconstructs_the_future_frame_with_the_true_pose():
    """Chapter 5's case: I_t warped into I_{t+n} with the forecast depth and pose."""
    source = textured(4)                                   # I_t
    depth = torch.full((1, 1, H, W), 10.0)                 # D_{t+n}: a fronto-parallel wall
    T = translation(x=0.4, z=0.5)[None]                    # T_{t <- t+n}
    target, _ = inverse_warp(source, depth, T, K, padding="border")   # I_{t+n} rendered from I_t
    options = ObjectiveOptions(smoothness=0.0, automask=False, scales=1)
    view = lambda pose: TargetView(target, source[:, None], disps_for(depth, 1), pose[:, None])  # noqa: E731
    true, _ = multi_target_loss([view(T)], K, to_depth, options)
    wrong, _ = multi_target_loss([view(torch.eye(4)[None])], K, to_depth, options)
    assert true.item() < 0.02 and wrong.item() > 5 * true.item()


def test_snippet_views_follow_the_chapter6_layout():
    spec = ch6((0, 1))            # targets 0, 1 with their +-1 sources, context -3..0
    T = len(spec.offsets)
    images = torch.arange(T, dtype=torch.float32)[None, :, None, None, None].expand(1, T, 3, H, W)
    disps = {t: disps_for(torch.full((1, 1, H, W), 5.0)) for t in spec.targets}
    poses = {t: torch.eye(4).expand(1, 2, 4, 4) for t in spec.targets}
    views = snippet_views(spec, images, disps, poses)
    for view, tgt in zip(views, spec.targets):
        assert view.target[0, 0, 0, 0] == spec.position(tgt)
        assert view.sources[0, :, 0, 0, 0].tolist() == [spec.position(tgt - 1), spec.position(tgt + 1)]
    with pytest.raises(ValueError, match="target 1"):
        snippet_views(spec, images, {0: disps[0]}, poses)


# ------------------------------------------------------------------------- encoders and decoder
TINY_SWIN = dict(embed_dim=16, depths=(1, 1, 1, 1), num_heads=(1, 1, 2, 2), window_size=4)


def test_a_tiny_swin_and_the_stride_driven_decoder_give_full_resolution_depth():
    torch.manual_seed(0)
    enc = Encoder("swin_tiny_patch4_window7_224", img_size=(64, 192), options=TINY_SWIN)
    assert enc.reductions == (4, 8, 16, 32) and enc.channels == (16, 32, 64, 128)
    feats = enc(torch.rand(2, 3, 64, 192))
    assert [tuple(f.shape) for f in feats] == [(2, c, 64 // r, 192 // r) for c, r in zip(enc.channels, enc.reductions)]
    dec = DepthDecoder(enc.channels, (8, 8, 16, 16, 32), scales=4, reductions=enc.reductions)
    assert dec.skip_index == {2: 0, 3: 1, 4: 2}           # no Swin feature at strides 2 and 1
    out = dec(feats)
    assert [tuple(o.shape) for o in out] == [(2, 1, 64 // 2 ** s, 192 // 2 ** s) for s in range(4)]
    depth = to_depth(out[0])
    assert torch.isfinite(depth).all() and (depth >= 0.1 - 1e-5).all() and (depth <= 100 + 1e-3).all()
    out[0].mean().backward()
    assert next(enc.parameters()).grad is not None        # trains end to end
    with pytest.raises(EncoderError, match="img_size"):
        Encoder("swin_tiny_patch4_window7_224", options=TINY_SWIN)


def test_the_decoder_reads_a_resnets_strides_as_before():
    torch.manual_seed(0)
    enc = Encoder("resnet18")
    assert enc.reductions == (2, 4, 8, 16, 32)
    torch.manual_seed(1)
    default = DepthDecoder(enc.channels, scales=4)
    torch.manual_seed(1)
    explicit = DepthDecoder(enc.channels, scales=4, reductions=enc.reductions)
    feats = enc(torch.rand(1, 3, 64, 96))
    for a, b in zip(default(feats), explicit(feats)):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="needs 5 decoder levels"):
        DepthDecoder(enc.channels, (8, 16, 32, 64), reductions=enc.reductions)
    with pytest.raises(ValueError, match="powers of two"):
        DepthDecoder((8, 16), (8, 8), reductions=(3, 6))


# ------------------------------------------------------------------------------------------- ATE
def test_compute_ate_known_answers():
    gt = np.array([[0.0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 0, 3], [0, 0, 4]])
    assert compute_ate(gt, gt / 7.0) == pytest.approx(0.0, abs=1e-12)          # right up to scale
    assert compute_ate(gt, gt / 7.0 + 5.0) == pytest.approx(0.0, abs=1e-12)    # and a start offset
    # pred = (0, 0.5, 1): s = sum(gt*p)/sum(p^2) = (0.5 + 2) / (0.25 + 1) = 2, residuals (0, 0, 0)
    # pred x-drift: pred = [(0,0,0), (1,0,1), (0,0,2)] vs gt [(0,0,0), (0,0,1), (0,0,2)]:
    # s = (1 + 4) / (2 + 4) = 5/6; errors (0,0,0), (5/6, 0, -1/6), (0, 0, -1/3);
    # sum of squares = 25/36 + 1/36 + 4/36 = 30/36; ATE = sqrt(30/36) / 3
    gt3 = np.array([[0.0, 0, 0], [0, 0, 1], [0, 0, 2]])
    pred3 = np.array([[0.0, 0, 0], [1, 0, 1], [0, 0, 2]])
    assert compute_ate(gt3, pred3) == pytest.approx(np.sqrt(30 / 36) / 3, rel=1e-12)
    with pytest.raises(ValueError):
        compute_ate(gt3, pred3[:2])


def test_snippet_ates_chain_the_relative_poses():
    steps = [translation(z=1.0).numpy().astype(np.float64) for _ in range(6)]       # 7 frames, 1 m apart
    assert snippet_positions(steps[:4])[:, 2].tolist() == [0, 1, 2, 3, 4]
    world = np.stack([translation(z=float(i)).numpy() for i in range(7)]).astype(np.float64)
    np.testing.assert_allclose(relative_poses(world), np.stack(steps))
    half = [np.diag([1, 1, 1, 1.0]) @ translation(z=0.5).numpy() for _ in range(6)]
    ates = snippet_ates(steps, half)
    assert len(ates) == 6 and np.allclose(ates, 0)       # scale-aligned: half the speed is no error
    assert len(snippet_ates(steps, half, full_snippets_only=True)) == 3   # starts 0, 1, 2 have 5 frames
    sideways = [translation(x=0.1, z=1.0).numpy() for _ in range(6)]
    assert (snippet_ates(steps, sideways) > 0).all()


# ------------------------------------------------------------------------------ stereo snippets
def test_stereo_snippets_carry_the_known_pose_and_a_flip_negates_the_baseline():
    spec = SnippetSpec("stereo", inputs=(0,), targets=(0,), sources={0: (-1, 1)}, stereo=True)
    assert spec != CH4 and "stereo=True" in repr(spec) and hash(spec) != hash(CH4)
    rng = np.random.default_rng(0)

    def frame(sequence, f):
        return {"image": rng.integers(0, 255, (H, W, 3), dtype=np.uint8), "K": K[0].numpy()}

    T_right_left = np.eye(4, dtype=np.float32)
    T_right_left[0, 3] = -0.54

    def stereo(sequence, f):
        return {"image": np.full((H, W, 3), f, dtype=np.uint8), "T_source_target": T_right_left}

    with pytest.raises(SnippetError, match="load_stereo"):
        SnippetDataset([("s", 5)], spec, frame)
    sample = SnippetDataset([("s", 5)], spec, frame, load_stereo=stereo)[0]
    assert sample["stereo_image"].shape == (1, 3, H, W) and sample["stereo_image"][0, 0, 0, 0] == 5 / 255
    assert sample["stereo_T"][0, 0, 3] == pytest.approx(-0.54)
    flipped = SnippetAugment(flip_p=1.0)(sample, torch.Generator().manual_seed(0))
    assert flipped["stereo_T"][0, 0, 3] == pytest.approx(0.54) and "stereo_image_aug" in flipped
    assert torch.equal(flipped["stereo_image"], sample["stereo_image"].flip(-1))


# ------------------------------------------------- rendered tiny KITTI: stereo and context frames
@pytest.fixture(scope="module")
def tiny_kitti(tmp_path_factory):
    from depthcast.config import SynthKittiConfig, preset
    from depthcast.data.synth.datasets import render_kitti

    root = tmp_path_factory.mktemp("kitti")
    render_kitti(SynthKittiConfig(height=48, width=160, train_drives=1, test_drives=1, frames=16, test_every=4,
                                  texture_detail=1.0, stop_drives=0), root, seed=5, workers=1)
    p = preset("smoke")
    return p.model_copy(update=dict(data=p.data.model_copy(update=dict(kitti_root=str(root)))))


def test_kitti_stereo_pose_is_the_calib_baseline_and_reconstructs_the_left_image(tiny_kitti):
    from depthcast.data.formats import synth_gt
    from depthcast.data.kitti_frames import KittiFrames, parse_sequence
    from depthcast.losses.photometric import photometric_error

    p = tiny_kitti
    frames = KittiFrames(p.data.root("kitti"), 48, 160)          # native size: GT depth lines up
    sequence = _first_drive(frames) + "/image_02"
    view = frames.stereo(sequence, 5)
    drive = frames.drive(parse_sequence(sequence)[0])
    assert view["T_source_target"][0, 3] == pytest.approx(-drive.calib.baseline_m, abs=1e-6)
    assert drive.calib.baseline_m == pytest.approx(0.54, abs=1e-3)
    left = torch.from_numpy(frames(sequence, 5)["image"]).permute(2, 0, 1)[None].float() / 255
    right = torch.from_numpy(view["image"]).permute(2, 0, 1)[None].float() / 255
    depth = torch.from_numpy(synth_gt.read_dense_depth(drive.path, 5, 2))[None, None].float()
    Kf = torch.from_numpy(frames(sequence, 5)["K"])[None]
    warped, inside = inverse_warp(right, depth, torch.from_numpy(view["T_source_target"])[None], Kf, padding="border")
    err_true = photometric_error(left, warped)[:, :, :, 20:-20].mean()
    err_none = photometric_error(left, right)[:, :, :, 20:-20].mean()
    assert err_true < 0.5 * err_none


def _first_drive(frames):
    from depthcast.data.kitti_frames import TRAIN_SPLIT
    from depthcast.data.formats import kitti_raw

    return kitti_raw.read_split(frames.root / TRAIN_SPLIT, frames.root)[0].folder


def test_context_frames_reach_the_evaluation_in_order(tiny_kitti, tmp_path):
    from depthcast.data.kitti_frames import KittiFrames
    from depthcast.evaluation.depth import evaluate
    from depthcast.models.registry import DepthModel

    p = tiny_kitti
    context = (-3, -2, -1, 0)
    frames = KittiFrames(p.data.root("kitti"), p.data.height, p.data.width)
    order = []

    def check(frames_batch, entries):
        for b, e in enumerate(entries):
            seq = f"{e.folder}/image_0{e.cam}"
            for k, o in enumerate(context):
                expected = torch.from_numpy(frames(seq, e.frame + o)["image"]).permute(2, 0, 1).float() / 255
                assert torch.allclose(frames_batch[b, k].cpu(), expected)
            order.append(e.frame)
        return torch.full((frames_batch.shape[0], 1, 8, 8), 10.0)

    result = evaluate(DepthModel("context", check, input_offsets=context), p, chapter="ch5", name="context",
                      results=tmp_path, progress=False)
    assert order and result["_meta"]["input_offsets"] == list(context)
    with pytest.raises(Exception, match="offset -40"):
        evaluate(DepthModel("far", check, input_offsets=(-40, 0)), p, chapter="ch5", name="far", results=tmp_path,
                 progress=False)
