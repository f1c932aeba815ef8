"""Chapter 3 day→night adapter: GAN building blocks, adapter, DeepLabV3+, the alternating loop,
data roles, routing, and every stage on a tiny hand-written RobotCar folder."""

import csv
import json
import re

import numpy as np
import pytest
import torch
from torch import nn

from depthcast.config import ConfigError, RuntimeConfig, TrainConfig, preset, validate
from depthcast.data.formats.robotcar import RobotCarWriter
from depthcast.errors import UserError
from depthcast.experiments import ch3_adapter as ch3
from depthcast.losses.gan import GAN_LOSSES, cycle_consistency_loss, discriminator_loss, generator_loss, identity_loss
from depthcast.metrics.image import detail_share_ratio, finest_detail_energy, finest_detail_share
from depthcast.models.adapter import UPSAMPLERS, Adapter, adapter_loss, upsampler
from depthcast.models.gan import (CycleGAN, ImagePool, PatchDiscriminator, ResnetGenerator, from_gan, init_weights,
                                  to_gan)
from depthcast.models.segmentation import DeepLabV3Plus, freeze
from depthcast.training.adversarial import fit_alternating
from training_toy import ToyStop

torch.set_num_threads(1)


# ------------------------------------------------------------------------------------ image pool

def test_pool_of_size_zero_passes_through():
    pool = ImagePool(0, (1, 2, 2))
    x = torch.randn(3, 1, 2, 2)
    assert pool.query(x) is x


def test_pool_fills_first_then_mixes_new_and_stored_images():
    torch.manual_seed(0)
    pool = ImagePool(4, (1, 1, 1))
    first = torch.arange(4.0).view(4, 1, 1, 1)
    assert torch.equal(pool.query(first), first)           # while filling: the images themselves
    assert int(pool.count) == 4 and torch.equal(pool.images, first)
    from_pool, fresh = 0, 0
    for k in range(200):
        new = torch.full((1, 1, 1, 1), 100.0 + k)
        before = pool.images.clone()
        out = pool.query(new)
        if out.item() == new.item():                         # the new image, pool untouched
            fresh += 1
            assert torch.equal(pool.images, before)
        else:                                                # a stored image, replaced by the new one
            from_pool += 1
            assert out.item() in before.flatten().tolist()
            assert (pool.images != before).sum() == 1 and new.item() in pool.images.flatten().tolist()
    assert 70 < from_pool < 130 and from_pool + fresh == 200  # probability 1/2 each


def test_pool_contents_are_module_state():
    pool = ImagePool(2, (1, 1, 1))
    pool.query(torch.ones(1, 1, 1, 1))
    other = ImagePool(2, (1, 1, 1))
    other.load_state_dict(pool.state_dict())
    assert int(other.count) == 1 and other.images[0].item() == 1.0
    with pytest.raises(ValueError, match="holds"):
        pool.query(torch.ones(1, 1, 2, 2))


# ------------------------------------------------------------------------------ GAN architectures

def test_init_is_normal_0_002():
    net = init_weights(nn.Sequential(nn.Conv2d(8, 64, 3), nn.BatchNorm2d(64)))
    w = net[0].weight.detach()
    assert abs(float(w.mean())) < 2e-3 and float(w.std()) == pytest.approx(0.02, rel=0.05)
    assert float(net[0].bias.detach().abs().max()) == 0.0
    assert float(net[1].weight.detach().mean()) == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("out_ch, norm, dropout", [(3, "instance", 0.0), (1, "batch", 0.5), (3, "none", 0.0)])
def test_resnet_generator_preserves_size_in_tanh_range(out_ch, norm, dropout):
    g = ResnetGenerator(3, out_ch, ngf=4, n_blocks=2, norm=norm, dropout=dropout)
    y = g(torch.randn(2, 3, 16, 24))
    assert y.shape == (2, out_ch, 16, 24) and y.abs().max() <= 1
    with pytest.raises(ValueError, match="multiple of 4"):
        g(torch.randn(1, 3, 18, 24))


def test_patchgan_has_the_70_pixel_receptive_field():
    d = PatchDiscriminator(3, ndf=4, n_layers=3, norm="none")
    x = torch.randn(1, 3, 256, 256, requires_grad=True)
    out = d(x)
    assert out.shape == (1, 1, 30, 30)   # pix2pix's 30×30 patch map at 256²
    out[0, 0, 15, 15].backward()
    rows = x.grad.abs().sum(dim=(0, 1, 3)).nonzero().flatten()
    cols = x.grad.abs().sum(dim=(0, 1, 2)).nonzero().flatten()
    assert len(rows) == 70 and len(cols) == 70


def test_conditional_discriminator_takes_both_images():
    d = PatchDiscriminator(in_channels=3 + 1, ndf=4, n_layers=2)
    assert d(torch.cat([torch.randn(2, 3, 32, 32), torch.randn(2, 1, 32, 32)], 1)).shape[:2] == (2, 1)


def test_gan_losses_known_values():
    ones, zeros = torch.ones(2, 1, 3, 3), torch.zeros(2, 1, 3, 3)
    assert discriminator_loss(ones, zeros, "lsgan") == 0 and generator_loss(ones, "lsgan") == 0
    assert discriminator_loss(zeros, ones, "lsgan") == pytest.approx(2.0)
    # logits 0 = probability 1/2: -log(1/2) per term
    assert discriminator_loss(zeros, zeros, "bce").item() == pytest.approx(2 * np.log(2))
    assert generator_loss(zeros, "bce").item() == pytest.approx(np.log(2))
    assert set(GAN_LOSSES) >= {"lsgan", "bce"}
    with pytest.raises(ValueError, match="unknown GAN loss 'hinge'"):
        generator_loss(zeros, "hinge")


def test_cycle_and_identity_terms_vanish_for_identity_generators():
    cg = CycleGAN(ngf=4, ndf=4, n_blocks=1, d_layers=2, pool_size=0, pool_shape=(16, 16))
    cg.G_ab, cg.G_ba = nn.Identity(), nn.Identity()
    a, b = torch.rand(2, 3, 16, 16) * 2 - 1, torch.rand(2, 3, 16, 16) * 2 - 1
    _, logs, fakes = cg.generator_objective(a, b)
    assert logs["cycle"] == 0 and logs["identity"] == 0
    assert torch.equal(fakes["fake_b"], a)
    x = torch.rand(4, 3, 8, 8)
    assert cycle_consistency_loss(x, x + 0.25) == pytest.approx(0.25) and identity_loss(x, x) == 0
    assert torch.allclose(from_gan(to_gan(x)), x)


def test_cyclegan_weights_follow_zhu_et_al():
    cg = CycleGAN(ngf=4, ndf=4, n_blocks=1, d_layers=2, pool_size=0, pool_shape=(16, 16),
                  lambda_cycle=10.0, lambda_identity=0.5)
    for g in (cg.G_ab, cg.G_ba):
        g.forward = lambda x: x + 0.1   # cycle error 0.2 per direction, identity error 0.1 per generator
    cg.D_a.forward = cg.D_b.forward = lambda x: torch.ones(x.shape[0], 1, 2, 2)  # adversarial terms 0
    a = b = torch.zeros(1, 3, 16, 16)
    loss, logs, _ = cg.generator_objective(a, b)
    assert logs["cycle"].item() == pytest.approx(0.4) and logs["identity"].item() == pytest.approx(0.2)
    assert loss.item() == pytest.approx(10 * 0.4 + 0.5 * 10 * 0.2)


# -------------------------------------------------------------------------------------- adapter

def test_adapter_preserves_shape_and_starts_as_identity():
    a = Adapter(width=4, levels=3, n_blocks=2)
    x = torch.rand(2, 3, 32, 48)
    assert torch.equal(a(x), x)
    with pytest.raises(ValueError, match="multiple of 8"):
        a(torch.rand(1, 3, 20, 48))
    kinds = {type(m).__name__ for m in a.modules()}
    assert {"ConvTranspose2d", "ReLU", "_ResBlock"} <= kinds


@pytest.mark.parametrize("kind", UPSAMPLERS)
def test_every_upsampling_keeps_the_adapter_an_identity_at_start(kind):
    a = Adapter(width=4, levels=2, n_blocks=1, upsample=kind)
    x = torch.rand(2, 3, 16, 24)
    assert a(x).shape == x.shape and torch.equal(a(x), x)


def test_transposed_convolutions_paint_a_period_2_grid_on_a_smooth_map_and_resize_conv_does_not():
    # The cause of the adapter's checkerboard: upsample a smooth (constant) map once with random
    # weights. A stride-2 transposed convolution gives the pixels of each 2x2 block their own
    # kernel taps (k = 2), or their own pairs of taps (k = 4, even overlap), so the block is a
    # fixed pattern; resizing then convolving gives a constant interior.
    torch.manual_seed(0)
    smooth = torch.ones(1, 8, 6, 6)
    energy = {}
    for kind in UPSAMPLERS:
        out = upsampler(kind, 8, 3)(smooth).detach()[..., 2:-2, 2:-2]   # interior: no border effects
        energy[kind] = float(finest_detail_energy(out)[0] / out.pow(2).mean())
    assert energy["transposed_k2"] > 0.1 and energy["transposed_k4"] > 0.1
    assert energy["resize_conv"] < 1e-10
    with pytest.raises(ValueError, match="unknown adapter upsampling"):
        upsampler("pixel_shuffle", 8, 3)


def test_finest_detail_energy_known_values():
    checker = (torch.arange(4)[:, None] + torch.arange(6)[None, :]) % 2 * 2.0 - 1   # +-1 checkerboard
    ramp = torch.arange(6.0).expand(4, 6)                                         # slope 1 along x
    images = torch.stack([checker, torch.full((4, 6), 0.7), ramp])[:, None].expand(3, 3, 4, 6)
    assert torch.allclose(finest_detail_energy(images), torch.tensor([1.0, 0.0, 0.25]))
    assert finest_detail_share(images[:1]) == pytest.approx(1.0)
    assert finest_detail_share(images[2:]) == pytest.approx(0.25 / (35 / 12))   # ramp 0..5: variance 35/12
    # a gain leaves the share alone; adding a checkerboard to the ramp raises it
    assert detail_share_ratio(images[2:] * 3, images[2:]) == pytest.approx(1.0)
    # ramp + half a checkerboard: detail 1/4 + 1/4 per pixel, energy 35/12 + 1/4 (the two are orthogonal)
    assert detail_share_ratio(images[2:] + 0.5 * images[:1], images[2:]) == pytest.approx(
        (0.5 / (35 / 12 + 0.25)) / (0.25 / (35 / 12)))
    with pytest.raises(ValueError, match="even height and width"):
        finest_detail_energy(torch.rand(1, 3, 5, 6))
    with pytest.raises(ValueError, match="constant"):
        finest_detail_share(images[1:2])
    with pytest.raises(ValueError, match="ratio undefined"):
        detail_share_ratio(images[:1], images[2:] * 0 + torch.arange(4.0)[:, None] // 2)


def test_adapter_is_trainable_through_every_layer():
    torch.manual_seed(0)
    a = Adapter(width=4, levels=2, n_blocks=1)
    opt = torch.optim.Adam(a.parameters(), lr=3e-3)
    x = torch.rand(4, 3, 16, 16) * 0.3
    target = (x * 2.5).clamp(0, 1)        # "brighten the night"
    losses = []
    for _ in range(40):
        loss = (a(x) - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in a.parameters())


def test_adapter_loss_known_values_and_no_gradient_to_the_target():
    big = 30.0
    p_first = torch.tensor([big, -big]).view(1, 2, 1, 1).repeat(1, 1, 2, 2)
    p_second = -p_first
    assert adapter_loss(p_first, p_first).item() == pytest.approx(0.0, abs=1e-6)
    assert adapter_loss(p_first, p_second).item() == pytest.approx(2.0, abs=1e-6)   # L1 of two one-hots
    even = torch.zeros(1, 2, 2, 2)                                                     # p = (1/2, 1/2)
    assert adapter_loss(even, p_first, "labels").item() == pytest.approx(1.0, abs=1e-6)  # 2 (1 - 1/2)
    assert adapter_loss(even, p_first, "probabilities").item() == pytest.approx(1.0, abs=1e-6)
    target = torch.randn(1, 2, 2, 2, requires_grad=True)
    pred = torch.randn(1, 2, 2, 2, requires_grad=True)
    adapter_loss(pred, target).backward()
    assert target.grad is None and pred.grad is not None
    with pytest.raises(ValueError, match="unknown adapter target"):
        adapter_loss(pred, target, "logits")


# --------------------------------------------------------------------------------- segmentation

def test_deeplab_output_and_frozen_model_passes_gradients_to_its_input():
    m = DeepLabV3Plus(19, encoder="resnet18", encoder_width=8, aspp_rates=(1, 2, 3), decoder_channels=8)
    x = torch.rand(2, 3, 64, 96, requires_grad=True)
    assert m(x).shape == (2, 19, 64, 96)
    freeze(m)
    assert not any(p.requires_grad for p in m.parameters()) and not m.training
    m(x).sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="timm ResNets only"):
        DeepLabV3Plus(19, encoder="efficientnet_b0", encoder_width=8)


def test_deeplab_is_the_library_model_with_the_narrow_encoder_and_its_features():
    import segmentation_models_pytorch as smp

    m = DeepLabV3Plus(19, encoder="resnet18", encoder_width=8, aspp_rates=(1, 2, 3), decoder_channels=8, output_stride=8)
    assert isinstance(m.net, smp.DeepLabV3Plus)
    assert list(m.net.encoder.out_channels)[-4:] == [8, 16, 32, 64]   # stage widths w, 2w, 4w, 8w
    x = torch.rand(2, 3, 32, 64)
    assert m(x).shape == (2, 19, 32, 64) and m.pooled_features(x).shape == (2, 64)
    assert m.net.encoder(x)[-1].shape[-2:] == (4, 8)                  # output stride 8: dilated, not strided
    with pytest.raises(RuntimeError, match="divisible by 8"):
        m(torch.rand(1, 3, 30, 64))


# ------------------------------------------------------------------------------- training loop

TOY_RUNTIME = RuntimeConfig(device="cpu", num_workers=0, deterministic=True, threads=1, cpu_capability="auto")


def _toy_gan(tmp_path, steps: int, name: str = "run", stop_after: int | None = None):
    cfg = TrainConfig(batch_size=2, lr=2e-4, weight_decay=0.0, max_steps=steps, checkpoint_every=3, log_every=1)
    torch.manual_seed(0)
    cg = CycleGAN(ngf=4, ndf=4, n_blocks=1, d_layers=2, pool_size=3, pool_shape=(16, 16))
    opts = {"generators": torch.optim.Adam(cg.generators(), lr=2e-4, betas=(0.5, 0.999)),
            "discriminators": torch.optim.Adam(cg.discriminators(), lr=2e-4, betas=(0.5, 0.999))}
    scheds = ch3._schedulers(opts, 6, 0.5)
    g = torch.Generator().manual_seed(1)
    data = ch3.Unpaired(torch.rand(6, 3, 24, 24, generator=g), torch.rand(5, 3, 24, 24, generator=g) * 0.3, crop=16)

    def stop(step: int, loss: float) -> None:   # called after the step's checkpoint
        if step == stop_after:
            raise ToyStop(f"stopped after step {step}")

    return fit_alternating(cg, opts, lambda m, b, u: ch3.cyclegan_step(m, *b, u), data, cfg, tmp_path / name,
                           seed=0, runtime=TOY_RUNTIME, schedulers=scheds, on_step_end=stop)


def test_alternating_loop_resumes_exactly(tmp_path):
    straight = _toy_gan(tmp_path, 6, "straight")
    with pytest.raises(ToyStop):   # unfinished: its step-3 checkpoint is the resume state
        _toy_gan(tmp_path, 6, "resumed", stop_after=3)
    assert not (tmp_path / "resumed" / "model.safetensors").exists()
    resumed = _toy_gan(tmp_path, 6, "resumed")   # continues from the step-3 checkpoint (pools, RNG, lr)
    assert resumed["resumed_from_step"] == 3
    assert resumed["weights_sha256"] == straight["weights_sha256"]
    assert (tmp_path / "resumed" / "model.safetensors").is_file()
    tsv = tmp_path / "straight/dvclive/plots/metrics/train/generators_loss.tsv"
    assert len(tsv.read_text().splitlines()) == 7


def test_adapter_term_reaches_the_generator():
    torch.manual_seed(0)
    cg = CycleGAN(ngf=4, ndf=4, n_blocks=1, d_layers=2, pool_size=0, pool_shape=(16, 16))
    A = Adapter(width=4, levels=2, n_blocks=1)
    nn.init.normal_(A.head.weight, 0, 0.1)  # a trained adapter is no longer the identity
    M = freeze(DeepLabV3Plus(19, encoder="resnet18", encoder_width=8, aspp_rates=(1, 2, 3), decoder_channels=8))
    day, night = torch.rand(2, 3, 32, 32), torch.rand(2, 3, 32, 32) * 0.3
    grads = {}

    def recorder(tag):
        def update(name, loss):
            cg.zero_grad(set_to_none=True)
            loss.backward()
            if name == "generators":
                grads[tag] = torch.cat([p.grad.flatten() for p in cg.G_ab.parameters()])
            return loss.item()
        return update

    def term(fake01):
        return adapter_loss(M(A(fake01)), M(day)), {}

    state = torch.get_rng_state()
    ch3.cyclegan_step(cg, day, night, recorder("plain"))
    torch.set_rng_state(state)
    ch3.cyclegan_step(cg, day, night, recorder("with_adapter"), term)
    assert not torch.allclose(grads["plain"], grads["with_adapter"])


def test_linear_decay_schedule():
    from depthcast.training.adversarial import linear_decay

    f = linear_decay(100, 0.5)
    assert [f(0), f(50), f(75), f(100)] == [1.0, 1.0, 0.5, 0.0]
    assert linear_decay(10, 1.0)(9) == 1.0


# ------------------------------------------------------------------------------ routing, config

def test_routing_sends_only_night_through_the_adapter():
    calls = []

    class Spy(nn.Module):
        def forward(self, x):
            calls.append(x.shape[0])
            return x * 0 + 1

    M = nn.Conv2d(3, 4, 1)
    x = torch.rand(3, 3, 8, 8)
    dev = torch.device("cpu")
    _, inputs = ch3.route(M, Spy(), x, "day", dev)
    assert calls == [] and torch.equal(inputs, x)
    _, inputs = ch3.route(M, Spy(), x, "night", dev)
    assert calls == [3] and torch.equal(inputs, torch.ones_like(x))
    _, inputs = ch3.route(M, None, x, "night", dev)   # the baseline: M alone
    assert torch.equal(inputs, x)
    with pytest.raises(UserError, match="no route for condition 'fog'"):
        ch3.route(M, Spy(), x, "fog", dev)


@pytest.mark.parametrize("key, value, expected", [
    ("crop", 48, "ch3_adapter: crop must be 0 or a multiple of 32"),
    ("crop", 128, "ch3_adapter: crop (128) exceeds the input size 96x128"),
    ("width", 100, "ch3_adapter.width: must be a multiple of 32"),
    ("cyclegan.lambda_cycle", -1.0, "ch3_adapter.cyclegan.lambda_cycle: Input should be greater than or equal to 0"),
    ("cyclegan.gan_loss", "hinge", "ch3_adapter.cyclegan.gan_loss: Input should be 'lsgan' or 'bce'"),
    ("adapter.target", "logits", "ch3_adapter.adapter.target: Input should be 'probabilities' or 'labels'"),
])
def test_bad_ch3_params_name_the_key(key, value, expected):
    raw = preset("cpu").model_dump()
    node = raw["ch3_adapter"]
    *parents, leaf = key.split(".")
    for p in parents:
        node = node[p]
    node[leaf] = value
    with pytest.raises(ConfigError) as err:
        validate(raw)
    assert str(err.value).startswith(expected), str(err.value)


# ------------------------------------------------------------------ data and the stages, tiny

TRAVERSALS = [("2014-01-01-10-00-00", "day", "train", ""), ("2014-01-01-22-00-00", "night", "train", ""),
              ("2014-01-02-10-00-00", "day", "test", "2014-01-02-22-00-00"),
              ("2014-01-02-22-00-00", "night", "test", "2014-01-02-10-00-00")]


def _write_robotcar(root, frames=4, size=(32, 48)):
    """Tiny traversals: left half road (0), right half building (2), sky row on top (10); night dark."""
    rng = np.random.default_rng(0)
    h, w = size
    labels = np.zeros((h, w), np.uint8)
    labels[:, w // 2:] = 2
    labels[: h // 4] = 10
    colour = {0: (90, 90, 90), 2: (180, 150, 120), 10: (120, 170, 230)}
    for name, condition, role, _ in TRAVERSALS:
        scale = 0.25 if condition == "night" else 1.0
        with RobotCarWriter(root, name, condition=condition) as wr:
            for f in range(frames):
                img = np.zeros((h, w, 3), np.float64)
                for c, rgb in colour.items():
                    img[labels == c] = rgb
                img = np.clip(img * scale + rng.normal(0, 8, img.shape), 0, 255).astype(np.uint8)
                wr.add_frame(1_000_000 + f * 62_500, img, semantic=labels)
    with open(root / "traversals.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["traversal", "condition", "role", "paired_with"])
        wr.writerows(TRAVERSALS)


def _tiny_params(root):
    raw = preset("smoke").model_dump()
    raw["data"]["robotcar_root"] = str(root)
    raw["ch3_adapter"].update(height=32, width=64, crop=32)   # resized from 32×48
    return validate(raw)


def test_roles_pairs_and_resizing(tmp_path):
    _write_robotcar(tmp_path)
    day = ch3.load_role(tmp_path, "day", "train", (32, 64))
    assert day.images.shape == (4, 32, 64, 3) and day.labels.shape == (4, 32, 64) and day.condition == "day"
    assert set(np.unique(day.labels)) == {0, 2, 10}                 # nearest-neighbour labels
    d, n = ch3.load_test_pairs(tmp_path, (32, 48))
    assert (d.timestamps == n.timestamps).all() and n.condition == "night"
    (tmp_path / "traversals.csv").unlink()
    with pytest.raises(UserError, match="traversals.csv: not found"):
        ch3.load_role(tmp_path, "day", "train", (32, 48))


def test_ambiguous_roles_are_refused(tmp_path):
    _write_robotcar(tmp_path)
    with open(tmp_path / "traversals.csv", "a") as f:
        f.write("2014-01-01-10-00-00,day,train,\n")
    with pytest.raises(UserError, match="exactly one day train traversal, found 2"):
        ch3.load_role(tmp_path, "day", "train", (32, 48))


@pytest.mark.timeout(300)
def test_every_stage_on_a_tiny_dataset(tmp_path, monkeypatch):
    data = tmp_path / "robotcar"
    _write_robotcar(data)
    monkeypatch.chdir(tmp_path)
    p = _tiny_params(data)
    for step in ch3.STEPS:
        out = ch3.run(step, p)
        assert out["steps"] == 3 and (tmp_path / ch3.run_dir(step) / "model.safetensors").is_file()
    res = ch3.run("evaluate", p)
    assert set(res["night"]) == set(ch3.SYSTEMS)
    for system in ch3.SYSTEMS:
        for protocol in ch3.PROTOCOLS:
            s = res["night"][system][protocol]
            assert 0 <= s["miou"] <= 1 and s["pixels"] == 4 * 32 * 64
            for test_set in ch3.TEST_SETS:
                rows = list(csv.DictReader(open(ch3.per_image_path(system, protocol, test_set))))
                assert len(rows) == 4 and {"item", "miou", "pixel_acc"} <= set(rows[0])
            assert 0 <= res["generated_night"][system][protocol]["miou"] <= 1
    assert set(res["adapted_detail_share"]["generated"]) == {"two_phase", "end_to_end"}
    assert set(res["translation"]) >= {"two_phase", "end_to_end", "test"}   # the test generator is measured too
    assert json.loads(ch3.METRICS.read_text())["day"]["exact"]["pixels"] == 4 * 32 * 64
    samples = np.load(ch3.SAMPLES)
    assert samples["day"].shape[1:] == (32, 64, 3) and samples["pred_end_to_end"].dtype == np.uint8
    first = ch3.SAMPLES.read_bytes()
    ch3.run("evaluate", p)
    assert ch3.SAMPLES.read_bytes() == first          # reproducible bytes (fixed zip timestamps)
    with pytest.raises(UserError, match="unknown ch3 adapter step"):
        ch3.run("train_everything", p)


def test_missing_weights_name_the_stage(tmp_path, monkeypatch):
    data = tmp_path / "robotcar"
    _write_robotcar(data)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError, match=r"cyclegan/model.safetensors: not found; run the stage"):
        ch3.run("two_phase", _tiny_params(data))


_DDP_SCRIPT = '''
import os, sys, torch
torch.set_num_threads(1)
from depthcast.config import RuntimeConfig, TrainConfig
from depthcast.experiments import ch3_adapter as ch3
from depthcast.models.gan import CycleGAN
from depthcast.training import state_dict_sha256
from depthcast.training.adversarial import fit_alternating
cfg = TrainConfig(batch_size=2, lr=2e-4, weight_decay=0.0, max_steps=3, checkpoint_every=2, log_every=1)
runtime = RuntimeConfig(device="cpu", num_workers=0, deterministic=True, threads=1, cpu_capability="auto")
torch.manual_seed(0)
cg = CycleGAN(ngf=4, ndf=4, n_blocks=1, d_layers=2, pool_size=2, pool_shape=(16, 16))
opts = {"generators": torch.optim.Adam(cg.generators(), lr=2e-4),
        "discriminators": torch.optim.Adam(cg.discriminators(), lr=2e-4)}
g = torch.Generator().manual_seed(1)
data = ch3.Unpaired(torch.rand(6, 3, 24, 24, generator=g), torch.rand(5, 3, 24, 24, generator=g), crop=16)
fit_alternating(cg, opts, lambda m, b, u: ch3.cyclegan_step(m, *b, u), data, cfg, sys.argv[1], seed=0, runtime=runtime)
weights = {k: v for k, v in cg.state_dict().items() if "pool" not in k}   # pools differ per rank by design
print(f"RANK {os.environ['RANK']} {state_dict_sha256(weights)}", flush=True)
'''


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_alternating_loop_under_torchrun_keeps_ranks_in_step(tmp_path):
    import subprocess
    import sys

    script = tmp_path / "ddp_gan.py"
    script.write_text(_DDP_SCRIPT)
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                           str(script), str(tmp_path / "run")], capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # both ranks share one pipe: find the records anywhere (a line may start with the other's output)
    digests = dict(re.findall(r"RANK (\d) ([0-9a-f]{64})", proc.stdout))
    assert set(digests) == {"0", "1"} and digests["0"] == digests["1"]   # gradients averaged: same steps
    assert (tmp_path / "run" / "model.safetensors").is_file()
