"""Chapter 5: the TAM, the forecasting snippets, the forecasting objective, tab:pose's protocol, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depthcast.config import ConfigError, Ch5VariantConfig, preset, validate
from depthcast.data.sequences import SnippetError, build_index, ch5
from depthcast.depthkit.common import Objective, family_loss
from depthcast.depthkit.forecast import ForecastLoss, Forecaster, build_forecaster
from depthcast.evaluation.odometry import snippet_starts, true_steps
from depthcast.geometry import inverse_warp, pose_vec_to_matrix
from depthcast.losses.reprojection import ObjectiveOptions
from depthcast.metrics.pose import compute_ate, snippet_positions
from depthcast.models import forecaster as fc

OURS = Ch5VariantConfig(family="tam", horizon=5, tam=True, shared_encoder=False, scales=4, automask=True)


def _tam(**kw) -> fc.TemporalAggregation:
    torch.manual_seed(0)
    args = dict(channels=8, feature_size=(2, 3), d_model=16, heads=2, layers=2, ffn=32, embed_channels=4)
    return fc.TemporalAggregation(**(args | kw)).eval()


# ------------------------------------------------------------------------------------------ the TAM
@pytest.mark.parametrize("k", [1, 2, 4, 7])
def test_tam_gives_one_token_per_frame_for_any_context_length(k):
    assert _tam()(torch.randn(3, k, 8, 2, 3)).shape == (3, k, 16)


def test_tam_depends_on_the_frames_order_and_only_through_the_temporal_encoding(monkeypatch):
    tam = _tam()
    x = torch.randn(2, 4, 8, 2, 3)
    perm = [2, 0, 3, 1]
    with torch.no_grad():
        out, shuffled = tam(x), tam(x[:, perm])
    # the present frame's token (what the decoder reads) changes when the past is reordered
    assert not torch.allclose(out[:, -1], shuffled[:, -1], atol=1e-4)
    # control: without the temporal encoding a transformer is permutation-equivariant, so the
    # test above would fail: the tokens are just permuted along with the frames
    monkeypatch.setattr(fc, "temporal_encoding", lambda k, d, device=None: torch.zeros(k, d))
    with torch.no_grad():
        plain, plain_shuffled = tam(x), tam(x[:, perm])
    torch.testing.assert_close(plain[:, perm], plain_shuffled, atol=1e-5, rtol=1e-5)


def test_temporal_encoding_gives_the_present_the_same_code_for_any_k():
    torch.testing.assert_close(fc.temporal_encoding(4, 16)[-1], fc.temporal_encoding(9, 16)[-1])
    assert fc.temporal_encoding(4, 16)[-1, 1::2].eq(1).all()   # offset 0: cos(0) = 1


@pytest.mark.parametrize("decoder", ["transposed", "monodepth2"])
@pytest.mark.parametrize("variant", list(preset("smoke").ch5.variants))
def test_every_variant_forecasts_full_resolution_depth_and_a_pose(variant, decoder):
    p = preset("smoke")
    net = p.ch5.model.model_copy(update={"encoder_weights": None, "pose_weights": None, "decoder_weights": None,
                                         "pose_decoder_weights": None, "decoder": decoder})
    v = p.ch5.variants[variant]
    model = build_forecaster(net, v, 4, (64, 192))
    disps, (axis_angle, translation) = model(torch.rand(2, 4, 3, 64, 192))
    assert [d.shape[-2:] for d in disps] == [(64 // 2**s, 192 // 2**s) for s in range(v.scales)]
    assert axis_angle.shape == translation.shape == (2, 3)
    with pytest.raises(ValueError, match="takes \\(B, 4, 3, H, W\\)"):
        model(torch.rand(2, 3, 3, 64, 192))


# ------------------------------------------------------------------------------------ snippets
def test_a_forecasting_snippet_never_crosses_a_drive_boundary():
    spec = ch5(10, context=4)          # frames t-3 .. t and t+10
    index = build_index({"a": range(20), "b": range(100, 118)}, spec)
    assert [t for s, t in index if s == "a"] == list(range(3, 10))     # 3 .. 9: t+10 <= 19
    assert [t for s, t in index if s == "b"] == list(range(103, 108))
    assert build_index({"a": range(12)}, spec) == []     # a drive shorter than k + n frames has none


def test_bad_context_and_horizon_are_refused_with_the_key():
    with pytest.raises(SnippetError, match="context length must be >= 1"):
        ch5(5, context=0)
    with pytest.raises(SnippetError, match="horizon n must be >= 1"):
        ch5(0)
    raw = preset("smoke").model_dump()
    raw["ch5"]["context"] = 0
    with pytest.raises(ConfigError, match="^ch5.context"):
        validate(raw)
    raw = preset("smoke").model_dump()
    raw["ch5"]["variants"]["ours_1s"]["tam"] = "yes"
    with pytest.raises(ConfigError, match="^ch5.variants.ours_1s.tam"):
        validate(raw)
    raw = preset("smoke").model_dump()
    raw["ch5"]["variants"]["forecast_monodepth2_1s"]["tam"] = True
    with pytest.raises(ConfigError, match="forecast_monodepth2 has no TAM"):
        validate(raw)
    raw = preset("smoke").model_dump()
    raw["ch5"]["variants"]["ours.1s"] = raw["ch5"]["variants"]["ours_1s"]
    with pytest.raises(ConfigError, match="ch5.variants"):
        validate(raw)
    raw = preset("smoke").model_dump()
    raw["ch5"]["pose"]["test_sequences"] = [8, 9]
    with pytest.raises(ConfigError, match="sequences \\[8\\] are both trained and tested on"):
        validate(raw)


# ------------------------------------------------------------------------- the forecasting objective
H, W = 48, 96
K = torch.tensor([[[60.0, 0, W / 2 - 0.5], [0, 60.0, H / 2 - 0.5], [0, 0, 1]]])


class _Oracle(Forecaster):
    """Returns a given depth of t+n and a given forecast pose ^{t+n}T_t, whatever the context."""

    def __init__(self, depth: torch.Tensor, axis_angle: torch.Tensor, translation: torch.Tensor):
        super().__init__(preset("smoke").ch5.model, OURS, 4)
        self.sigma = (1 / depth - 1 / self.max_depth) / (1 / self.min_depth - 1 / self.max_depth)
        self.pose_vec = (axis_angle, translation)
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def forward(self, context):
        self._check(context)
        return [self.sigma], self.pose_vec


def _textured(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, H // 4, W // 4, generator=g)
    return torch.nn.functional.interpolate(coarse, size=(H, W), mode="bilinear", align_corners=False)


def _forecast_batch(axis_angle, translation):
    """A snippet t-3..t, t+5 where I_{t+5} is I_t seen from the camera moved by ^{t+5}T_t."""
    present = _textured(1)
    depth = torch.full((1, 1, H, W), 8.0)
    T_source_target = pose_vec_to_matrix(axis_angle, translation, invert=True)   # T_{t <- t+n}
    future, _ = inverse_warp(present, depth, T_source_target, K, padding="border")
    spec = ch5(5, context=4)
    frames = [_textured(10 + i) for i in range(3)] + [present, future]   # offsets -3, -2, -1, 0, 5
    return spec, depth, {"image": torch.stack(frames, dim=1), "K": K}


def test_forecasting_objective_is_near_zero_with_the_true_depth_and_pose_and_not_with_a_wrong_pose():
    axis_angle, translation = torch.tensor([[0.0, 0.02, 0.0]]), torch.tensor([[0.1, 0.0, 0.6]])
    spec, depth, batch = _forecast_batch(axis_angle, translation)
    options = ObjectiveOptions(smoothness=0.0, automask=False, scales=1)
    loss_fn = family_loss(_Oracle(depth, axis_angle, translation), Objective(spec, options))
    assert isinstance(loss_fn, ForecastLoss)
    true, _ = loss_fn(_Oracle(depth, axis_angle, translation), batch)
    wrong, _ = loss_fn(_Oracle(depth, axis_angle, -translation), batch)
    still, _ = loss_fn(_Oracle(depth, torch.zeros(1, 3), torch.zeros(1, 3)), batch)
    assert true.item() < 0.03
    assert wrong.item() > 3 * true.item() and still.item() > 3 * true.item()


def test_the_forecasting_loss_refuses_sources_other_than_the_present():
    axis_angle, translation = torch.zeros(1, 3), torch.zeros(1, 3)
    spec, depth, batch = _forecast_batch(axis_angle, translation)
    odd = ch5(5, context=4, sources=(4,))
    batch["image"] = torch.cat([batch["image"][:, :4], batch["image"][:, 3:4], batch["image"][:, 4:]], dim=1)
    loss_fn = family_loss(_Oracle(depth, axis_angle, translation), Objective(odd))
    with pytest.raises(ValueError, match="warps the present frame"):
        loss_fn(_Oracle(depth, axis_angle, translation), batch)


# --------------------------------------------------------------------------------- tab:pose protocol
def test_snippet_starts_need_the_context_and_five_poses_n_apart():
    assert snippet_starts(range(30), context=4, n=5) == list(range(3, 10))   # s + 20 <= 29
    assert snippet_starts(range(30), context=1, n=1) == list(range(0, 26))  # the community's 5 consecutive frames
    # frame 10 missing: no start whose poses (5: 5, 10, ..) or context (10 .. 13) need it
    starts = set(snippet_starts([*range(10), *range(11, 40)], context=4, n=5))
    assert not {5, 10, 11, 12, 13} & starts and {3, 4, 6, 7, 8, 9, 14} <= starts


def test_true_steps_chain_back_to_the_trajectory_and_score_zero():
    rng = np.random.default_rng(0)
    poses = [np.eye(4)]
    for _ in range(25):   # a wiggly forward drive, camera-to-first-camera
        step = pose_vec_to_matrix(torch.tensor(rng.normal(0, 0.02, 3)), torch.tensor([0.05, 0.0, 1.0])).numpy()
        poses.append(poses[-1] @ step)
    poses = np.stack(poses)
    steps = true_steps(poses, [2, 7, 12, 17], n=5)
    positions = snippet_positions(steps)
    want = (np.linalg.inv(poses[2]) @ poses[[2, 7, 12, 17, 22]])[:, :3, 3]
    np.testing.assert_allclose(positions, want, atol=1e-9)
    assert compute_ate(positions, positions * 3.0) == pytest.approx(0, abs=1e-12)   # scale-aligned


def test_a_frame_pair_pose_encoder_is_tiled_over_the_context(tmp_path):
    from safetensors.torch import save_file

    from depthcast.models.encoders import Encoder

    torch.manual_seed(0)
    pair = Encoder("resnet18", in_chans=6)
    path = tmp_path / "pose_encoder.safetensors"
    save_file({k: v.contiguous() for k, v in pair.net.state_dict().items()}, str(path))
    net = fc.ContextPoseNet("resnet18", frames=4, weights=path).eval()
    pair.eval()
    # the same pair repeated twice over the 4-frame context gives the pair encoder's features
    x = torch.rand(1, 2, 3, 64, 96)
    with torch.no_grad():
        want = pair(x.flatten(1, 2))[-1]
        got = net.encoder(torch.cat([x, x], dim=1).flatten(1, 2))[-1]
    torch.testing.assert_close(got, want, atol=1e-4, rtol=1e-4)


class _FakeOdometry:
    """Two sequences of a wiggly forward drive: what evaluate_pose reads of OdometryFrames."""

    def __init__(self, n_frames: int = 40):
        rng = np.random.default_rng(1)
        self.poses = {}
        for name in ("09", "10"):
            poses = [np.eye(4)]
            for _ in range(n_frames - 1):
                step = pose_vec_to_matrix(torch.tensor(rng.normal(0, 0.01, 3)),
                                          torch.tensor([rng.normal(0, 0.05), 0.0, 1.0])).numpy()
                poses.append(poses[-1] @ step)
            self.poses[name] = np.stack(poses)

    def frames(self, name):
        return list(range(len(self.poses[name])))

    def camera_poses(self, name):
        return self.poses[name]


def test_evaluate_pose_scores_the_true_motion_zero_and_a_reversed_one_badly(tmp_path):
    import pandas as pd

    from depthcast.evaluation.odometry import evaluate_pose, mean_step_predictor

    odo = _FakeOdometry()
    truth = lambda seq, ts: torch.from_numpy(true_steps(odo.poses[seq], ts, 5))  # noqa: E731

    def reversed_(seq, ts):
        T = true_steps(odo.poses[seq], ts, 5).copy()
        T[:, :3, 3] *= -1
        return torch.from_numpy(T)

    good = evaluate_pose(truth, odo, [9, 10], context=4, n=5, name="truth", results=tmp_path)
    assert all(s["ate_mean"] < 1e-9 and s["n_snippets"] == 40 - 3 - 20 for s in good["sequences"].values())
    assert good["translation_cosine"]["mean"] == pytest.approx(1.0)
    bad = evaluate_pose(reversed_, odo, [9, 10], context=4, n=5, name="reversed", results=tmp_path)
    # the ATE's least-squares scale turns negative and aligns a reversed trajectory perfectly: the
    # protocol cannot see the direction, the cosine can
    assert bad["translation_cosine"]["mean"] < -0.99 and bad["sequences"]["09"]["ate_mean"] < 1e-9
    rows = pd.read_csv(tmp_path / "ch5/per_image/pose_truth_ate.csv")
    assert list(rows.columns) == ["item", "sequence", "start", "ate"] and rows["item"].iloc[0] == "09 000003"
    # mean odometry: one constant forward step, right in direction, wrong in the wiggles
    step, meta = mean_step_predictor(odo, [9], n=5)
    mean = evaluate_pose(step, odo, [10], context=4, n=5, name="mean", results=tmp_path, meta=meta)
    assert mean["translation_cosine"]["mean"] > 0.95 and 0 < mean["sequences"]["10"]["ate_mean"]
    assert meta["mean_translation"][2] == pytest.approx(5.0, rel=0.05)
    with pytest.raises(ValueError, match="too short"):
        evaluate_pose(truth, _FakeOdometry(20), [9], context=4, n=5, name="short", results=tmp_path)


def test_still_context_feeds_the_present_frame_in_every_slot():
    from depthcast.experiments.ch5_diagnosis import still_context
    from depthcast.models.registry import DepthModel

    seen = []
    model = DepthModel("f", lambda frames: seen.append(frames.clone()) or torch.ones(frames.shape[0], 1, 2, 2),
                       input_offsets=(-3, -2, -1, 0), target_offset=5)
    frames = torch.arange(4.0).view(1, 4, 1, 1, 1).expand(1, 4, 3, 2, 2)
    still = still_context(model)
    still.predict(frames)
    assert still.target_offset == 5 and still.input_offsets == model.input_offsets
    assert torch.equal(seen[0], torch.full_like(frames, 3.0))   # the present (offset 0) everywhere


# ------------------------------------------------------------- the objective on the rendered street
@pytest.fixture(scope="module")
def tiny_street(tmp_path_factory):
    from depthcast.config import SynthKittiConfig
    from depthcast.data.synth.datasets import render_kitti

    root = tmp_path_factory.mktemp("kitti")
    render_kitti(SynthKittiConfig(height=48, width=160, train_drives=1, test_drives=1, frames=16, test_every=4,
                                  texture_detail=1.0, stop_drives=0), root, seed=7, workers=1)
    return root


def test_gt_depth_of_t_plus_n_and_the_true_pose_reconstruct_the_static_street(tiny_street):
    """With the GT depth of t+5 and the true ^{t+5}T_t, I_t warped into t+5 matches I_{t+5} on the
    static pixels t sees (L1 0.041 measured at 48x160, where 5 frames of forward motion magnify
    the textures near the pre-filter's limit; a still camera: 0.122), and the oracle forecaster's
    loss is far below a still camera's."""
    from depthcast.data.formats import kitti_raw, synth_gt
    from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames
    from depthcast.geometry import sample_image, source_pixel_coords

    frames = KittiFrames(tiny_street, 48, 160)               # native size: the GT lines up
    folder = kitti_raw.read_split(tiny_street / TRAIN_SPLIT, tiny_street)[0].folder
    drive = frames.drive(folder)
    t, n = 6, 5
    image = lambda f: torch.from_numpy(frames(f"{folder}/image_02", f)["image"]).permute(2, 0, 1)[None].float() / 255  # noqa: E731
    gt = lambda f: torch.from_numpy(synth_gt.read_dense_depth(drive.path, f, 2))[None, None].float()  # noqa: E731
    depth = gt(t + n)
    world = synth_gt.read_camera_poses(drive.path)
    T_t_tn = torch.from_numpy(np.linalg.inv(world[t]) @ world[t + n]).float()[None]   # camera t+n -> camera t
    Kf = torch.from_numpy(frames(f"{folder}/image_02", t)["K"])[None]
    warped, inside = inverse_warp(image(t), depth, T_t_tn, Kf, padding="border")
    pix, z = source_pixel_coords(depth, Kf, T_t_tn)
    seen = sample_image(gt(t), pix, "zeros", "nearest")      # not occluded in t: the surface t sees there
    static = (inside.bool() & (depth > 0) & (seen > 0) & ((z - seen).abs() < 0.05 * z)
              & torch.from_numpy(~synth_gt.read_dynamic(drive.path, t + n))[None, None])
    assert static.float().mean() > 0.5
    l1 = lambda a, b: (a - b).abs().mean(1, keepdim=True)[static].mean().item()  # noqa: E731
    err, still = l1(warped, image(t + n)), l1(image(t), image(t + n))
    assert err < 0.06 and err < 0.4 * still

    # the same through ForecastLoss: an oracle forecaster with that depth and pose
    T_tn_t = torch.linalg.inv(T_t_tn)[0]
    from depthcast.geometry.se3 import matrix_to_axis_angle

    axis_angle, translation = matrix_to_axis_angle(T_tn_t[:3, :3])[None], T_tn_t[:3, 3][None]
    spec = ch5(n, context=4)
    batch = {"image": torch.stack([image(t + o) for o in spec.offsets], dim=1), "K": Kf}
    options = ObjectiveOptions(smoothness=0.0, automask=False, scales=1)
    true = _Oracle(depth.clamp(0.1, 100), axis_angle, translation)
    loss_fn = family_loss(true, Objective(spec, options))
    oracle, _ = loss_fn(true, batch)
    standing, _ = loss_fn(_Oracle(depth.clamp(0.1, 100), torch.zeros(1, 3), torch.zeros(1, 3)), batch)
    # measured 0.158 vs 0.261: the whole image, occluded and moving pixels and the SSIM term included
    assert standing.item() > 1.5 * oracle.item()


def test_the_forecaster_starts_as_the_single_frame_model_it_is_given(tmp_path):
    """With the kit's decoder started from a trained Monodepth2-style model, the TAM's map enters
    through zero weights: the untrained forecaster's D(t+n) is that model's D(t)."""
    from safetensors.torch import save_file

    from depthcast.depthkit.monodepth import MonocularDepthPose

    p = preset("smoke")
    torch.manual_seed(0)
    single = MonocularDepthPose(p.ch4.model.model_copy(update={"encoder_weights": None, "pose_weights": None}))
    single.eval()
    weights, encoder = tmp_path / "model.safetensors", tmp_path / "encoder.safetensors"
    save_file({k: v.contiguous() for k, v in single.state_dict().items()}, str(weights))
    save_file({k: v.contiguous() for k, v in single.encoder.net.state_dict().items()}, str(encoder))
    net = p.ch5.model.model_copy(update={"encoder_weights": str(encoder), "pose_weights": None,
                                         "decoder_weights": str(weights), "pose_decoder_weights": None,
                                         "decoder": "monodepth2"})
    model = build_forecaster(net, OURS, 4, (64, 192)).eval()
    context = torch.rand(1, 4, 3, 64, 192)
    with torch.no_grad():
        torch.testing.assert_close(model.depth_outputs(context)[0], single.depth_outputs(context[:, -1])[0],
                                   atol=1e-5, rtol=1e-4)
    with pytest.raises(ValueError, match="transposed decoder has no trained counterpart"):
        build_forecaster(net.model_copy(update={"decoder": "transposed"}), OURS, 4, (64, 192))


@pytest.mark.parametrize("horizon", [5, 10])
def test_the_forecast_pose_starts_as_the_pair_network_extrapolated_at_constant_velocity(tmp_path, horizon):
    """Started from a frame-pair pose network (encoder tiled over the context, decoder output scaled
    by n), the forecast motion of the context (a, b, a, b) is exactly n times the pair network's
    motion of (a, b): the tiled first convolution sees (A a + B b + A a + B b) / 2 = A a + B b."""
    from safetensors.torch import save_file

    from depthcast.depthkit.monodepth import MonocularDepthPose

    p = preset("smoke")
    torch.manual_seed(0)
    single = MonocularDepthPose(p.ch4.model.model_copy(update={"encoder_weights": None, "pose_weights": None}))
    with torch.no_grad():   # a trained-looking pose network: outputs well away from zero
        single.pose.decoder[-1].bias.copy_(torch.tensor([0.5, -1.0, 2.0, 3.0, -4.0, 20.0]))
    single.eval()
    weights, pose_encoder = tmp_path / "model.safetensors", tmp_path / "pose_encoder.safetensors"
    save_file({k: v.contiguous() for k, v in single.state_dict().items()}, str(weights))
    save_file({k: v.contiguous() for k, v in single.pose.encoder.net.state_dict().items()}, str(pose_encoder))
    net = p.ch5.model.model_copy(update={"encoder_weights": None, "decoder_weights": None, "decoder": "monodepth2",
                                         "pose_weights": str(pose_encoder), "pose_decoder_weights": str(weights),
                                         "pose_width": 256})
    a, b = torch.rand(2, 3, 64, 192), torch.rand(2, 3, 64, 192)
    with torch.no_grad():
        pair = single.pose(a, b)
        for variant in (OURS, p.ch5.variants["forecast_monodepth2_500ms"]):
            model = build_forecaster(net, variant.model_copy(update={"horizon": horizon}), 4, (64, 192)).eval()
            forecast = model(torch.stack([a, b, a, b], dim=1))[1]
            for got, one_step in zip(forecast, pair):
                torch.testing.assert_close(got, horizon * one_step, atol=1e-5, rtol=1e-4)
            assert forecast[1].abs().max() > 0.1   # not the near-identity pose of a fresh decoder
    scratch = build_forecaster(net.model_copy(update={"pose_decoder_weights": None}), OURS, 4, (64, 192)).eval()
    with torch.no_grad():
        fresh = scratch(torch.stack([a, b, a, b], dim=1))[1]
    assert not torch.allclose(fresh[1], horizon * pair[1], atol=1e-3)   # the check can fail


def test_tab_pose_models_start_from_the_baseline_only_with_warm_start(tmp_path):
    """ch5.pose.warm_start: the non-forecasting network is the trained Monodepth2-style model it
    names, tensor for tensor; without it (the thesis) both start from scratch; a trained run is
    rebuilt from scratch before its own weights are loaded."""
    from safetensors.torch import save_file

    from depthcast.depthkit.monodepth import MonocularDepthPose
    from depthcast.experiments.ch5 import Ch5Error, build_pose_model

    p = preset("smoke")
    torch.manual_seed(1)
    baseline = MonocularDepthPose(p.ch4.model.model_copy(update={"encoder_weights": None, "pose_weights": None}),
                                  scales=p.ch5.loss.scales)
    weights = tmp_path / "model.safetensors"
    save_file({k: v.contiguous() for k, v in baseline.state_dict().items()}, str(weights))
    net = p.ch5.model.model_copy(update={"encoder_weights": None, "pose_weights": None, "decoder_weights": str(weights),
                                         "pose_decoder_weights": None})

    def with_pose(warm: bool, model=net):
        ch5 = p.ch5.model_copy(update={"model": model, "pose": p.ch5.pose.model_copy(update={"warm_start": warm})})
        return p.model_copy(update={"ch5": ch5})

    warm = build_pose_model(with_pose(True), "monodepth2").state_dict()
    assert all(torch.equal(warm[k], v) for k, v in baseline.state_dict().items())
    for scratch in (build_pose_model(with_pose(False), "monodepth2"),
                    build_pose_model(with_pose(True), "monodepth2", weights=False)):
        assert not torch.equal(scratch.state_dict()["pose.decoder.6.weight"], warm["pose.decoder.6.weight"])
    with pytest.raises(Ch5Error, match="warm_start needs ch5.model.decoder_weights"):
        build_pose_model(with_pose(True, net.model_copy(update={"decoder_weights": None})), "monodepth2")


def test_a_horizon_longer_than_the_drives_and_a_missing_context_frame_are_one_clear_error(tiny_street, tmp_path):
    import shutil

    from depthcast.data.formats import kitti_raw
    from depthcast.data.kitti_frames import KittiFrames
    from depthcast.evaluation.depth import evaluate
    from depthcast.experiments.ch5 import Ch5Error, training_set
    from depthcast.models.registry import DepthModel

    p = preset("smoke")
    p = p.model_copy(update=dict(data=p.data.model_copy(update=dict(kitti_root=str(tiny_street)))))
    with pytest.raises(Ch5Error, match="no snippet has the 4 context frames and the frame t\\+20"):
        training_set(p, ch5(20, context=4))     # the drives have 16 frames
    assert len(training_set(p, ch5(5, context=4))) > 0

    root = tmp_path / "kitti"
    shutil.copytree(tiny_street, root)
    entry = kitti_raw.read_split(root / "splits/eigen/test_files.txt", root)[0]
    frames = KittiFrames(root, 64, 192)
    image = frames.drive(entry.folder).path / "image_02" / "data" / f"{entry.frame - 2:010d}.png"
    image.unlink()
    p = p.model_copy(update=dict(data=p.data.model_copy(update=dict(kitti_root=str(root)))))
    model = DepthModel("f", lambda x: torch.ones(x.shape[0], 1, 8, 8), input_offsets=(-3, -2, -1, 0), target_offset=5)
    with pytest.raises(Exception, match=f"input frame {entry.frame - 2} \\(offset -2\\) does not exist"):
        evaluate(model, p, chapter="ch5", name="m", results=tmp_path / "r", progress=False)
    assert not (tmp_path / "r/ch5/metrics/m.json").exists()
