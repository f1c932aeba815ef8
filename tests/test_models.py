"""Networks of the depth core: shapes, weights from a local file only, pose conventions, and the
chapter-4 baseline trained a few steps end to end on a tiny synthetic KITTI."""

from __future__ import annotations

import pytest
import torch

from depthcast.config import preset
from depthcast.geometry import pose_vec_to_matrix
from depthcast.models.depth_decoder import DepthDecoder
from depthcast.models.encoders import Encoder, EncoderError
from depthcast.models.pose import PoseNet, pair_to_source_target


def test_encoder_and_decoder_shapes_for_any_batch():
    enc = Encoder("resnet18")
    assert enc.reductions == (2, 4, 8, 16, 32)
    dec = DepthDecoder(enc.channels, (8, 16, 32, 64, 128), scales=4)
    for B in (1, 3):
        outs = dec(enc(torch.rand(B, 3, 64, 192)))
        assert [tuple(o.shape) for o in outs] == [(B, 1, 64 // 2**s, 192 // 2**s) for s in range(4)]
        assert all(((o > 0) & (o < 1)).all() for o in outs)  # sigmoid maps


def test_encoder_weights_come_from_a_local_file_only(tmp_path):
    from safetensors.torch import save_file
    import timm

    torch.manual_seed(1)
    donor = timm.create_model("resnet18", pretrained=False)
    path = tmp_path / "resnet18.safetensors"
    save_file({k: v.contiguous() for k, v in donor.state_dict().items()}, str(path))
    enc = Encoder("resnet18", weights=path)
    torch.testing.assert_close(enc.net.conv1.weight, donor.conv1.weight)
    torch.testing.assert_close(enc.net.layer4[1].conv2.weight, donor.layer4[1].conv2.weight)
    with pytest.raises(EncoderError, match="not found"):
        Encoder("resnet18", weights=tmp_path / "missing.pth")
    with pytest.raises(EncoderError, match="not a timm model"):
        Encoder("resnet_does_not_exist")


def test_pose_of_an_earlier_source_is_the_inverse_of_the_network_output():
    g = torch.Generator().manual_seed(0)
    aa, t = 0.1 * torch.randn(4, 3, generator=g), torch.randn(4, 3, generator=g)
    T_later_earlier = pose_vec_to_matrix(aa, t)
    # source after the target: the network's (target, source) output is T_source_target itself
    torch.testing.assert_close(pair_to_source_target(aa, t, source_is_earlier=False), T_later_earlier)
    # source before the target: (source, target) gives T_target_source; the warp needs its inverse
    product = pair_to_source_target(aa, t, source_is_earlier=True) @ T_later_earlier
    torch.testing.assert_close(product, torch.eye(4).expand(4, 4, 4), atol=1e-5, rtol=0)


def test_pose_net_starts_near_identity_and_takes_six_channels():
    net = PoseNet("resnet18")
    aa, t = net(torch.rand(2, 3, 64, 192), torch.rand(2, 3, 64, 192))
    assert aa.shape == t.shape == (2, 3)
    assert aa.abs().max() < 0.05 and t.abs().max() < 0.05  # outputs scaled by 0.01


@pytest.fixture(scope="module")
def tiny_kitti_params(tmp_path_factory):
    from depthcast.config import SynthKittiConfig
    from depthcast.data.synth.datasets import render_kitti

    root = tmp_path_factory.mktemp("kitti")
    render_kitti(SynthKittiConfig(height=48, width=160, train_drives=1, test_drives=1, frames=16, test_every=4, texture_detail=1.0,
                                  stop_drives=0), root, seed=5, workers=1)
    p = preset("smoke")
    # from scratch: the smoke preset names the pre-training stage's weights, which no test has made
    ch4 = p.ch4.model_copy(update=dict(model=p.ch4.model.model_copy(update=dict(encoder_weights=None,
                                                                                pose_weights=None))))
    return p.model_copy(update=dict(data=p.data.model_copy(update=dict(kitti_root=str(root))), ch4=ch4))


def test_baseline_trains_and_loads_for_evaluation(tiny_kitti_params, tmp_path):
    from depthcast.experiments import ch4
    from depthcast.models.registry import load_depth_model

    p = tiny_kitti_params
    metrics = ch4.train(p, run_dir=tmp_path / "run")
    assert metrics["steps"] == p.ch4.train.max_steps and torch.isfinite(torch.tensor(metrics["final_loss"]))
    assert (tmp_path / "run" / "dvclive" / "plots" / "metrics" / "val" / "abs_rel.tsv").is_file()
    model = load_depth_model("monodepth2", tmp_path / "run", p)
    depth = model.predict(torch.rand(2, 1, 3, p.data.height, p.data.width))
    assert depth.shape == (2, 1, p.data.height, p.data.width)
    assert (depth >= p.ch4.model.min_depth - 1e-4).all() and (depth <= p.ch4.model.max_depth + 1e-3).all()
    with pytest.raises(ValueError, match="unknown chapter-4 model"):
        ch4.train(p, "nonexistent")


def test_training_steps_lower_the_objective_on_a_fixed_batch(tiny_kitti_params):
    from torch.utils.data import default_collate

    from depthcast.experiments import ch4
    from depthcast.losses.reprojection import ObjectiveOptions

    p = tiny_kitti_params
    torch.manual_seed(0)
    model = ch4.build_model(p.ch4)
    data = ch4.training_set(p, p.ch4)
    batch = default_collate([data[i] for i in (0, len(data) // 2)])
    loss_fn = ch4.make_loss_fn(ch4.CH4, ObjectiveOptions.from_config(p.ch4.loss), "fp32")
    opt = torch.optim.Adam(model.parameters(), lr=2e-4)
    losses = []
    for _ in range(15):
        loss, logs = loss_fn(model, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert set(logs) == {"photometric", "smoothness", "automask_kept"}
    assert min(losses[-3:]) < 0.9 * losses[0]


def test_bf16_objective_and_gradient_match_fp32(tiny_kitti_params):
    """bf16 autocast computes the same objective and descent direction as fp32 at the same weights.

    One forward and backward instead of a training run: on a CPU without native bf16 (AVX2 only,
    as here) the emulated kernels take about 14 times as long as fp32, and the fp32 test above
    already shows that these steps lower the objective."""
    from torch.utils.data import default_collate

    from depthcast.experiments import ch4
    from depthcast.losses.reprojection import ObjectiveOptions

    p = tiny_kitti_params
    torch.manual_seed(0)
    model = ch4.build_model(p.ch4)
    data = ch4.training_set(p, p.ch4)
    batch = default_collate([data[0]])
    losses, grads = {}, {}
    for precision in ("fp32", "bf16"):
        loss_fn = ch4.make_loss_fn(ch4.CH4, ObjectiveOptions.from_config(p.ch4.loss), precision)
        model.zero_grad()
        loss, _ = loss_fn(model, batch)
        loss.backward()
        losses[precision] = loss.item()
        grads[precision] = torch.cat([q.grad.flatten() for q in model.parameters() if q.grad is not None])
    assert losses["bf16"] != losses["fp32"]   # autocast ran: bf16 rounding shows in the value
    assert losses["bf16"] == pytest.approx(losses["fp32"], rel=0.02)
    assert torch.nn.functional.cosine_similarity(grads["fp32"], grads["bf16"], dim=0) > 0.98


def test_automask_warmup_trains_the_first_steps_unmasked(tiny_kitti_params):
    from torch.utils.data import default_collate

    from depthcast.experiments import ch4
    from depthcast.losses.reprojection import ObjectiveOptions

    p = tiny_kitti_params
    torch.manual_seed(0)
    model = ch4.build_model(p.ch4)
    data = ch4.training_set(p, p.ch4)
    batch = default_collate([data[0], data[len(data) // 2]])
    loss_fn = ch4.make_loss_fn(ch4.CH4, ObjectiveOptions.from_config(p.ch4.loss), "fp32", automask_warmup=2)
    kept = []
    for step in (0, 1, 2, 7):  # fit calls at_step(steps done) before each step, resumes included
        loss_fn.at_step(step)
        with torch.no_grad():
            kept.append(loss_fn(model, batch)[1]["automask_kept"].item())
    assert kept[0] == kept[1] == 1.0  # warm-up: every pixel counts
    assert kept[2] == kept[3] < 0.95  # then the thesis's auto-mask
