"""Chapter 6, STDepthFormer: the state predictor's recursion, the one differentiated context frame,
the spatio-temporal consistency objective on the rendered street, E2's latent, bad input, and the
paper preset's network at 192x640."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from depthcast.config import ConfigError, preset, validate
from depthcast.data.sequences import ch6
from depthcast.depthkit.common import Objective, family_loss
from depthcast.depthkit.stdepth import SpatioTemporalLoss, STDepthFormer
from depthcast.losses.reprojection import ObjectiveOptions
from depthcast.models.stdepthformer import StateRollout, VariationalStatePredictor, deinterleave, interleave

SMOKE = preset("smoke").ch6
NET = SMOKE.model.model_copy(update={"pose_weights": None})


def _model(variant: str = "ours", net=NET, size=(64, 192)) -> STDepthFormer:
    torch.manual_seed(0)
    return STDepthFormer(net, SMOKE.variants[variant], 4, size).eval()


def _rollout(kind: str) -> StateRollout:
    torch.manual_seed(0)
    return StateRollout([8, 16], [(4, 8), (2, 4)], (0, 1, 3, 5), kind, embed=8, heads=[2, 2], depth=2, window=2).eval()


# ------------------------------------------------------------------------------ stage 3: the rollout
def test_the_shared_state_predictor_applied_m_times_is_m_calls_of_one_module():
    rollout = _rollout("shared")
    assert len(rollout.transitions) == 1
    x = [torch.randn(2, 8, 4, 8), torch.randn(2, 16, 2, 4)]
    with torch.no_grad():
        states = rollout(x)
        f = rollout.transition(1)
        manual = {0: x}
        current = x
        for m in range(1, 6):
            current = [fs(c) for fs, c in zip(f, current)]
            manual[m] = current
    assert sorted(states) == [0, 1, 3, 5]
    for m in (0, 1, 3, 5):
        for got, want in zip(states[m], manual[m]):
            torch.testing.assert_close(got, want)
    assert not torch.allclose(states[1][0], states[5][0])   # the steps are different states


def test_e1_has_one_transition_per_step_and_chains_them():
    rollout = _rollout("unshared")
    assert len(rollout.transitions) == 5
    assert rollout.transition(1) is not rollout.transition(2)
    x = [torch.randn(1, 8, 4, 8), torch.randn(1, 16, 2, 4)]
    with torch.no_grad():
        states = rollout(x)
        current = x
        for m in (1, 2, 3):
            current = [f(c) for f, c in zip(rollout.transition(m), current)]
    for got, want in zip(states[3], current):
        torch.testing.assert_close(got, want)
    with torch.no_grad():   # the shared rule would give another state
        shared = x
        for _ in range(3):
            shared = [f(c) for f, c in zip(rollout.transition(1), shared)]
    assert not torch.allclose(shared[0], states[3][0])


def test_interleaving_puts_every_frame_of_a_location_side_by_side_and_inverts():
    frames = torch.arange(2 * 4 * 3 * 2 * 5, dtype=torch.float32).view(2, 4, 3, 2, 5)
    tokens = interleave(frames)
    assert tokens.shape == (2, 2, 20, 3)
    for i in range(4):   # column x * k + i is frame i at x
        torch.testing.assert_close(tokens[:, :, 3 * 4 + i], frames[:, i, :, :, 3].permute(0, 2, 1))
    torch.testing.assert_close(deinterleave(tokens, 4), frames)


# ----------------------------------------------------------------- stage 1: one differentiated frame
def test_gradients_reach_the_backbone_through_the_present_frame_only_but_every_frame_is_used():
    model = _model()
    context = torch.rand(1, 4, 3, 64, 192, requires_grad=True)
    out = model(context)
    sum(d[0].sum() for d in out.values()).backward()
    grad = context.grad
    assert grad[:, -1].abs().sum() > 0
    assert torch.count_nonzero(grad[:, :-1]) == 0
    assert all(p.grad is not None for p in model.backbone.parameters() if p.requires_grad)
    with torch.no_grad():   # the past frames still shape the output (through the ST-block)
        moved = context.detach().clone()
        moved[:, 0] = torch.rand_like(moved[:, 0])
        assert not torch.allclose(model(moved)[5][0], out[5][0].detach())


def test_every_variant_outputs_its_targets_at_four_scales_and_refuses_a_wrong_context():
    for name in ("ours", "e1_unshared", "e2_vae", "e3_stereo", "inference_only"):
        model = _model(name)
        with torch.no_grad():
            out = model(torch.rand(2, 4, 3, 64, 192))
        assert sorted(out) == list(SMOKE.variants[name].targets)
        assert [tuple(d.shape) for d in out[max(out)]] == [(2, 1, 64 // 2 ** s, 192 // 2 ** s) for s in range(4)]
        assert (model.pose is None) == SMOKE.variants[name].stereo
    with pytest.raises(ValueError, match="k=4 takes"):
        _model()(torch.rand(1, 3, 3, 64, 192))


def test_the_single_frame_variant_is_the_network_on_the_present_frame_alone():
    from depthcast.experiments.ch6 import snippet_spec

    params = preset("smoke")
    variant = params.ch6.single_frame
    assert params.ch6.context_of(variant) == 1 and params.ch6.context_of(params.ch6.variants["ours"]) == 4
    spec = snippet_spec(params.ch6, variant)
    assert spec.offsets == (-1, 0, 1) and spec.inputs == (0,)   # its target's neighbours only: no past context
    torch.manual_seed(0)
    model = STDepthFormer(NET, variant, 1, (64, 192)).eval()
    with torch.no_grad():
        out = model(torch.rand(2, 1, 3, 64, 192))
    assert list(out) == [0] and out[0][0].shape == (2, 1, 64, 192)
    with pytest.raises(ValueError, match="k=1 takes"):
        model(torch.rand(2, 4, 3, 64, 192))


def test_a_variant_starts_from_the_single_frame_model_where_the_tensors_fit(tmp_path):
    from safetensors.torch import save_file

    from depthcast.experiments.ch6 import warm_start

    torch.manual_seed(1)
    single = STDepthFormer(NET, SMOKE.single_frame, 1, (64, 192))
    save_file({k: v.contiguous() for k, v in single.state_dict().items()}, tmp_path / "model.safetensors")
    model = _model("ours")
    before = {k: v.clone() for k, v in model.state_dict().items()}
    started = warm_start(model, tmp_path / "model.safetensors")
    after, given = model.state_dict(), single.state_dict()
    assert started["loaded"] + started["kept"] == len(after) and started["loaded"] > started["kept"] > 0
    for key, value in after.items():
        fits = key in given and given[key].shape == value.shape
        torch.testing.assert_close(value, given[key] if fits else before[key], msg=key)
    assert any(k.startswith("backbone.") for k in given) and all(   # the backbone and decoder all come over
        torch.equal(after[k], given[k]) for k in given if k.startswith(("backbone.", "decoder.")))
    assert any(k.startswith("rollout.") for k in after if torch.equal(after[k], before[k]))   # the state predictor is new
    with pytest.raises(FileNotFoundError, match="single-frame model"):
        warm_start(model, tmp_path / "absent.safetensors")


# ------------------------------------------------------------------------- E2: the Gaussian latent
def test_e2_draws_different_hypotheses_from_different_noise_and_records_its_kl():
    model = _model("e2_vae")
    context = torch.rand(1, 4, 3, 64, 192)
    vaes = [m for m in model.modules() if isinstance(m, VariationalStatePredictor)]
    assert vaes

    def sample(seed: int) -> torch.Tensor:
        for m in vaes:
            m.generator = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            return model(context)[5][0]

    first, second, again = sample(1), sample(2), sample(1)
    torch.testing.assert_close(again, first)            # the same noise, the same hypothesis
    assert not torch.allclose(first, second)            # other noise, another one
    assert model.rollout.take_kl() is None              # evaluation keeps no KL term (it would pile up)
    model.train()
    model(context)
    kl = model.rollout.take_kl()
    assert kl is not None and kl.item() >= 0 and model.rollout.take_kl() is None   # training: taken once


# ------------------------------------------------------- the objective on the rendered street
@pytest.fixture(scope="module")
def tiny_street(tmp_path_factory):
    from depthcast.config import SynthKittiConfig
    from depthcast.data.synth.datasets import render_kitti

    root = tmp_path_factory.mktemp("kitti")
    render_kitti(SynthKittiConfig(height=48, width=160, train_drives=1, test_drives=1, frames=16, test_every=4,
                                  texture_detail=1.0, stop_drives=0), root, seed=7, workers=1)
    return root


class _OraclePose(nn.Module):
    """Returns given triplet poses ``(4B, 2, 3)`` twice, whatever the frames."""

    def __init__(self, axis_angle, translation):
        super().__init__()
        self.value = (axis_angle, translation)

    def forward(self, triplets):
        return self.value


class _Oracle(STDepthFormer):
    """Gives the GT depth of every target and the true triplet poses."""

    def __init__(self, depths: dict[int, torch.Tensor], axis_angle, translation):
        nn.Module.__init__(self)
        self.context, self.targets = 4, tuple(depths)
        self.min_depth, self.max_depth, self.kl_weight = NET.min_depth, NET.max_depth, 0.0
        self.sigmas = {t: (1 / d - 1 / self.max_depth) / (1 / self.min_depth - 1 / self.max_depth)
                       for t, d in depths.items()}
        self.pose = _OraclePose(axis_angle, translation)
        self.rollout = StateRollout([8], [(2, 2)], (0,), "shared", 8, [2], 1, 2)
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, context):
        return {t: [s] for t, s in self.sigmas.items()}


def test_gt_depths_and_true_poses_make_the_consistency_objective_small_for_every_target(tiny_street):
    """With the GT depth of each target and the true motions of its triplet, every target's term
    of sec:objectivefn is far below a still camera's (the whole image, moving and occluded pixels
    and the SSIM term included), and far below the true depth with the motions swapped."""
    from depthcast.data.formats import kitti_raw, synth_gt
    from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames
    from depthcast.geometry.se3 import matrix_to_axis_angle

    frames = KittiFrames(tiny_street, 48, 160)
    folder = kitti_raw.read_split(tiny_street / TRAIN_SPLIT, tiny_street)[0].folder
    drive = frames.drive(folder)
    t, spec = 5, ch6()
    image = lambda f: torch.from_numpy(frames(f"{folder}/image_02", f)["image"]).permute(2, 0, 1).float() / 255  # noqa: E731
    world = synth_gt.read_camera_poses(drive.path)

    def motion(earlier, later):   # ^{later}T_{earlier}: earlier camera points into the later camera
        T = torch.from_numpy(np.linalg.inv(world[later]) @ world[earlier]).float()
        return matrix_to_axis_angle(T[:3, :3]), T[:3, 3]

    depths = {tgt: torch.from_numpy(synth_gt.read_dense_depth(drive.path, t + tgt, 2))[None, None].float()
              .clamp(NET.min_depth, NET.max_depth) for tgt in spec.targets}
    pairs = [(motion(t + g - 1, t + g), motion(t + g, t + g + 1)) for g in spec.targets]
    axis_angle = torch.stack([torch.stack([a[0], b[0]]) for a, b in pairs])
    translation = torch.stack([torch.stack([a[1], b[1]]) for a, b in pairs])
    batch = {"image": torch.stack([image(t + o) for o in spec.offsets])[None],
             "K": torch.from_numpy(frames(f"{folder}/image_02", t)["K"])[None]}
    options = ObjectiveOptions(smoothness=0.0, automask=False, scales=1)
    oracle = _Oracle(depths, axis_angle, translation)
    loss_fn = family_loss(oracle, Objective(spec, options))
    assert isinstance(loss_fn, SpatioTemporalLoss)
    _, true = loss_fn(oracle, batch)
    _, still = loss_fn(_Oracle(depths, torch.zeros_like(axis_angle), torch.zeros_like(translation)), batch)
    _, swapped = loss_fn(_Oracle(depths, axis_angle, -translation), batch)
    for tgt in spec.targets:
        key = f"target_{tgt}"
        assert true[key] < 0.6 * still[key], (tgt, true[key], still[key])
        assert true[key] < 0.6 * swapped[key]


def test_the_stereo_variant_needs_stereo_snippets_and_the_objective_its_targets():
    model = _model("e3_stereo")
    spec = ch6()
    batch = {"image": torch.rand(1, len(spec.offsets), 3, 64, 192), "K": torch.eye(3)[None]}
    with pytest.raises(ValueError, match="needs stereo snippets"):
        family_loss(model, Objective(spec))(model, batch)
    with pytest.raises(ValueError, match="model outputs"):
        family_loss(_model(), Objective(ch6((0, 1))))(_model(), {**batch, "image": batch["image"][:, :6]})


def test_the_stereo_scale_search_finds_the_factor_of_a_plane_and_builds_it_into_the_decoder():
    """A fronto-parallel plane at 10 m seen by a rig of baseline 0.54 m (the right image is the
    left one shifted by f b / Z = 4 px); the stereo model's heads give a constant depth of 10/8 m.
    The search must pick 8 of the candidates and leave the model predicting 10 m."""
    from depthcast.depthkit.stdepth import fit_stereo_scale, predict_states, scaled_sigmoid

    model = _model("e3_stereo")
    z, factor, baseline, disparity = 10.0, 8.0, 0.54, 4
    a, b = 1 / model.min_depth - 1 / model.max_depth, 1 / model.max_depth
    sigma_true = torch.tensor((1 / z - b) / a)            # the sigmoid of 10 m ...
    # ... and the one that scaled_sigmoid(., 8) takes to it: the heads' start
    start = torch.sigmoid(torch.logit(sigma_true) + np.log(factor))
    torch.testing.assert_close(scaled_sigmoid(start, factor), sigma_true)
    with torch.no_grad():
        for head in model.decoder.heads:
            head.conv.weight.zero_()
            head.conv.bias.fill_(float(torch.logit(start)))
    torch.manual_seed(0)   # a smooth texture, so that neighbouring factors misalign visibly
    left = torch.nn.functional.interpolate(torch.rand(1, 3, 16, 48), size=(64, 192), mode="bilinear")
    right = torch.roll(left, shifts=-disparity, dims=-1)   # x_right = x_left - f b / Z
    spec = dataclasses.replace(ch6(), stereo=True)
    n = len(spec.targets)
    T = torch.eye(4).repeat(1, n, 1, 1)
    T[..., 0, 3] = -baseline                               # left-camera points in the right camera
    K = torch.tensor([[disparity * z / baseline, 0, 96], [0, disparity * z / baseline, 32], [0, 0, 1]])[None]
    batch = {"image": left[:, None].repeat(1, len(spec.offsets), 1, 1, 1), "K": K,
             "stereo_image": right[:, None].repeat(1, n, 1, 1, 1), "stereo_T": T}
    loss = family_loss(model, Objective(spec, ObjectiveOptions(scales=1)))
    result = fit_stereo_scale(model, loss, [batch], [2.0, 4.0, 8.0, 16.0, 32.0])
    assert result["factor"] == 8.0, result
    depth = predict_states(model, batch["image"][:, :4], model.min_depth)
    torch.testing.assert_close(depth[0], torch.full_like(depth[0], z), rtol=1e-4, atol=0)
    with pytest.raises(ValueError, match="stereo"):
        fit_stereo_scale(_model(), loss, [batch], [1.0])


def test_the_evaluation_runs_the_network_once_for_all_its_states():
    from depthcast.depthkit.stdepth import stdepth_predictor
    from depthcast.experiments.ch6_evaluation import StateCache

    model = _model()
    calls = []
    model.register_forward_hook(lambda *_: calls.append(1))
    cache = StateCache(model, NET.eval_min_depth)
    context = torch.rand(2, 4, 3, 64, 192)
    got = {t: cache.predictor(t)(context) for t in (0, 1, 3, 5)}
    assert len(calls) == 1
    cache.predictor(0)(context.clone())                    # the same pixels: no new pass
    assert len(calls) == 1
    cache.predictor(0)(torch.rand(2, 4, 3, 64, 192))       # another batch: a pass of its own
    assert len(calls) == 2
    for t, depth in got.items():
        torch.testing.assert_close(depth, stdepth_predictor(model, t, NET.eval_min_depth)(context))
    with pytest.raises(ValueError, match="states"):
        cache.predictor(2)


def test_the_state_change_ignores_a_global_scale_and_measures_a_local_change():
    from depthcast.experiments.ch6_evaluation import StateCache, state_change

    cache = StateCache(_model(), NET.eval_min_depth)
    present = torch.ones(1, 1, 2, 2)
    cache.states = {b"a": {0: present, 1: 3.0 * present, 3: torch.tensor([[[[1.0, 1.0], [1.0, 3.0]]]])},
                    b"b": {0: present, 1: present, 3: present}}
    change = state_change(cache, [1, 3])
    assert change["images"] == 2
    assert change["relative_change_from_t"] == {"1": 0.0, "3": pytest.approx(0.25)}   # (0 + 0.5) / 2 images
    assert change["relative_change_from_previous"] == {"0->1": 0.0, "1->3": pytest.approx(0.25)}


def test_bad_chapter_6_parameters_are_refused_with_the_key():
    raw = preset("smoke").model_dump()
    raw["ch6"]["variants"]["ours"]["scored"] = [0, 2]
    with pytest.raises(ConfigError, match="scored"):
        validate(raw)
    raw = preset("smoke").model_dump()
    raw["ch6"]["model"]["st_window"] = 3
    with pytest.raises(ConfigError, match="st_window"):
        validate(raw)


def test_a_frame_pair_pose_encoder_starts_the_triplet_network_as_the_mean_of_its_two_pairs(tmp_path):
    from safetensors.torch import save_file

    from depthcast.models.encoders import Encoder
    from depthcast.models.stdepthformer import TripletPoseNet

    torch.manual_seed(0)
    pair = Encoder("resnet18", in_chans=6)
    save_file({k: v.contiguous() for k, v in pair.net.state_dict().items()}, tmp_path / "pose.safetensors")
    net = TripletPoseNet("resnet18", tmp_path / "pose.safetensors", width=16)
    w, w_pair = net.encoder.net.conv1.weight, pair.net.conv1.weight
    a, b = w_pair[:, :3], w_pair[:, 3:]
    torch.testing.assert_close(w, torch.cat([a / 2, (a + b) / 2, b / 2], dim=1))
    torch.testing.assert_close(w.sum(dim=1), w_pair.sum(dim=1))   # a constant input: the same response
    torch.testing.assert_close(net.encoder.net.layer4[1].conv2.weight, pair.net.layer4[1].conv2.weight)


# ------------------------------------------------------------------------------- the paper network
def test_the_paper_network_builds_and_trains_one_step_at_192x640():
    """Swin-T, ST-block and state predictor of the thesis at its input size: a forward and backward
    pass of one snippet (shape check of the GPU configuration)."""
    paper = preset("paper").ch6
    model = STDepthFormer(paper.model, paper.variants["ours"], paper.context, (192, 640))
    assert model.backbone.channels == (96, 192, 384, 768)
    out = model(torch.rand(1, 4, 3, 192, 640))
    assert [tuple(d.shape) for d in out[5]] == [(1, 1, 192 // 2 ** s, 640 // 2 ** s) for s in range(4)]
    axis_angle, translation = model.pose(torch.rand(1, 3, 3, 192, 640))
    assert axis_angle.shape == translation.shape == (1, 2, 3)
    (sum(d[0].mean() for d in out.values()) + translation.sum()).backward()
    assert model.backbone.net.patch_embed.proj.weight.grad is not None
