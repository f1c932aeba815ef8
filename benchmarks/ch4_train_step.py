"""Speed of the chapter-4 Monodepth2-style training step and of depth inference, on this machine.

One training step = depth network on the target, pose network on both (source, target) pairs,
the objective over four scales upsampled to full resolution with two sources, minimum
reprojection and auto-mask, backward and an Adam step — what ``train_ch4_monodepth2`` does per
batch (the data loading excluded). Measured at the ``cpu`` preset's size and at the thesis's
192x640, in fp32 and with bf16 autocast (``ch4.precision``); inference fps of the depth network
at 192x640.

``reference design``: the same networks and objective written the way the widely used public
implementation organises it — the pose network run once per source, every source warped and
scored on its own, the identity (auto-mask) error recomputed at every scale, pixel grids built
anew per call, SSIM through a 3x3 average-pooling layer — so the ratio shows what removing that
waste buys. Both compute the same loss (checked here on the first batch, in eval mode; see below).
"""

from __future__ import annotations

import os

import torch
import torch.nn.functional as F

from depthcast.config import preset
from depthcast.experiments import ch4
from depthcast.geometry import pose_vec_to_matrix
from depthcast.losses.photometric import edge_aware_smoothness
from depthcast.losses.reprojection import IDENTITY_TIE_BREAK, ObjectiveOptions


def synthetic_batch(B: int, H: int, W: int, seed: int = 0) -> dict:
    """``B`` snippets of three smooth random frames at ``H`` x ``W`` with the KITTI-like intrinsics."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(B, 3, 3, H // 8, W // 8, generator=g)
    images = F.interpolate(coarse.flatten(0, 1), size=(H, W), mode="bilinear", align_corners=False)
    K = torch.tensor([[0.58 * W, 0, 0.5 * W - 0.5], [0, 1.92 * H, 0.5 * H - 0.5], [0, 0, 1.0]])
    return {"image": images.view(B, 3, 3, H, W), "K": K.expand(B, 3, 3).clone()}


# ---- the reference organisation (see the module docstring), for the ratio only ----------------

def _ref_ssim(x, y):
    pool = torch.nn.AvgPool2d(3, 1)
    pad = torch.nn.ReflectionPad2d(1)
    x, y = pad(x), pad(y)
    mu_x, mu_y = pool(x), pool(y)
    sx = pool(x * x) - mu_x**2
    sy = pool(y * y) - mu_y**2
    sxy = pool(x * y) - mu_x * mu_y
    n = (2 * mu_x * mu_y + 0.01**2) * (2 * sxy + 0.03**2)
    d = (mu_x**2 + mu_y**2 + 0.01**2) * (sx + sy + 0.03**2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def _ref_pe(a, b):
    return 0.85 * _ref_ssim(a, b).mean(1, True) + 0.15 * (a - b).abs().mean(1, True)


def _ref_warp(src, depth, T, K):
    B, _, H, W = depth.shape
    v, u = torch.meshgrid(torch.arange(H, dtype=depth.dtype), torch.arange(W, dtype=depth.dtype), indexing="ij")
    pix = torch.stack([u, v, torch.ones_like(u)]).view(1, 3, -1).expand(B, 3, -1)
    cam = (torch.linalg.inv(K) @ pix) * depth.view(B, 1, -1)
    cam = torch.cat([cam, torch.ones_like(cam[:, :1])], 1)
    P = (K @ T[:, :3, :])
    p = P @ cam
    uv = p[:, :2] / (p[:, 2:3] + 1e-7)
    grid = torch.stack([uv[:, 0] / (W - 1), uv[:, 1] / (H - 1)], -1).view(B, H, W, 2) * 2 - 1
    return F.grid_sample(src, grid, padding_mode="border", align_corners=True)


def reference_loss(model, batch, options: ObjectiveOptions):
    images = batch["image"]
    K = batch["K"]
    target = images[:, 1]
    H, W = target.shape[-2:]
    disps = model.depth_outputs(target)
    poses = {}
    for o, (a, b) in ((-1, (images[:, 0], target)), (1, (target, images[:, 2]))):
        aa, t = model.pose(a, b)  # one pose-network call per source
        poses[o] = pose_vec_to_matrix(aa, t, invert=o < 0)
    total = 0
    for s, disp in enumerate(disps):
        disp_up = F.interpolate(disp, (H, W), mode="bilinear", align_corners=False)
        depth = model.to_depth(disp_up)
        reproj, ident = [], []
        for o, src in ((-1, images[:, 0]), (1, images[:, 2])):
            reproj.append(_ref_pe(target, _ref_warp(src, depth, poses[o], K)))
            ident.append(_ref_pe(target, src) - IDENTITY_TIE_BREAK)  # recomputed at every scale; our tie rule
        combined = torch.cat(ident + reproj, 1)
        best, idx = combined.min(1, keepdim=True)
        mu = (idx >= len(ident)).float()
        img_s = F.interpolate(target, size=disp.shape[-2:], mode="area") if s else target
        total = total + (mu * best).mean() + options.smoothness * edge_aware_smoothness(disp, img_s) / 2**s
    return total / len(disps)


# ---- measurement --------------------------------------------------------------------------------

def model_and_step(ch, batch, precision: str, channels_last: bool = False):
    """The baseline of ``ch`` (seed 0), its loss, and one Adam training step on ``batch`` as a closure."""
    torch.manual_seed(0)
    model = ch4.build_model(ch)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    loss_fn = ch4.make_loss_fn(ch4.CH4, ObjectiveOptions.from_config(ch.loss), precision)

    def step():
        loss, _ = loss_fn(model, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return model, loss_fn, step


def _eval_loss(ch, batch, precision: str, channels_last: bool = False) -> float:
    """The loss of the untrained model (seed 0) in eval mode: the arms compute the same thing."""
    model, loss_fn, _ = model_and_step(ch, batch, precision, channels_last)
    model.eval()
    with torch.no_grad():
        return float(loss_fn(model, batch)[0])


def _timed(timeit, step, threads: int, B: int) -> dict:
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        t = timeit(step)
    finally:
        torch.set_num_threads(before)
    return {**t, "threads": threads, "samples_per_s": B / t["median_s"]}


# The cpu preset's training step before the depth-kit issue (bf16 autocast; `dvc repro` set no
# thread count, so torch used one thread per core) against the one chosen now. On a CPU without
# native bf16 (no AVX-512 BF16 / AMX: this machine's AMD EPYC) oneDNN has no bf16 convolution and
# torch falls back to its slow reference kernel, ~20x slower than fp32.
BEFORE = dict(precision="bf16", threads=None, channels_last=False)


def run(cfg, timeit) -> dict:
    params = preset("cpu")
    ch = params.ch4
    # speed does not depend on the initial weights: no pre-trained file needed to run this
    ch = ch.model_copy(update=dict(model=ch.model.model_copy(update=dict(encoder_weights=None, pose_weights=None))))
    options = ObjectiveOptions.from_config(ch.loss)
    B = ch.train.batch_size
    cores = os.cpu_count() or 1
    chosen = dict(precision=ch.precision, threads=params.runtime.threads, channels_last=False)
    before = dict(BEFORE, threads=cores)
    results = {"batch_size": B, "encoder": ch.model.encoder, "before": before, "chosen": chosen,
               "steps": {}, "inference": {}}
    H, W = params.data.height, params.data.width
    batch = synthetic_batch(B, H, W)
    arms = {
        "before (bf16)": before,
        "fp32, 1 thread": dict(precision="fp32", threads=1, channels_last=False),
        f"fp32, {cores} threads": dict(precision="fp32", threads=cores, channels_last=False),
        f"fp32, {cores} threads, channels-last": dict(precision="fp32", threads=cores, channels_last=True),
        "chosen": chosen,
    }
    reference = _eval_loss(ch, batch, "fp32")
    for name, arm in arms.items():
        _, _, step = model_and_step(ch, batch, arm["precision"], arm["channels_last"])
        loss = _eval_loss(ch, batch, arm["precision"], arm["channels_last"])
        results["steps"][f"{H}x{W}/{name}"] = {
            **_timed(timeit, step, arm["threads"], B), **arm, "loss": loss,
            # bf16 rounds activations: equal to 1e-3 relative; fp32 arms to 1e-4 (channels-last picks
            # other convolution kernels: round-off differs)
            "same_loss": abs(loss - reference) < (1e-3 if arm["precision"] == "bf16" else 1e-4) * abs(reference)}
    base = results["steps"][f"{H}x{W}/before (bf16)"]["median_s"]
    for entry in results["steps"].values():
        entry["speedup_over_before"] = base / entry["median_s"]

    # the widely used public organisation of the same computation, fp32, same initial weights
    torch.manual_seed(0)
    ref_model = ch4.build_model(ch)
    ref_opt = torch.optim.Adam(ref_model.parameters(), lr=1e-4)
    # Same loss, checked in eval mode: in training mode our pose network sees both pairs as one
    # batch, so its batch-norm statistics (not the computation) differ from one call per pair.
    # Up to 1e-3 relative: with the near-identity poses of an untrained network, warped and
    # unwarped errors tie on many pixels and float round-off (~1e-5) flips their auto-mask.
    ref_model.eval()
    with torch.no_grad():
        ref = float(reference_loss(ref_model, batch, options))
    ref_model.train()

    def ref_step():
        loss = reference_loss(ref_model, batch, options)
        ref_opt.zero_grad(set_to_none=True)
        loss.backward()
        ref_opt.step()

    _, _, ours_step = model_and_step(ch, batch, "fp32")
    ours_t, ref_t = _timed(timeit, ours_step, cores, B), _timed(timeit, ref_step, cores, B)
    results["steps"][f"{H}x{W}/reference_design_fp32"] = {
        **ref_t, "same_loss": abs(reference - ref) < 1e-3 * max(abs(ref), 1e-8), "loss_ours": reference,
        "loss_reference": ref, "speedup_ours_over_reference": ref_t["median_s"] / ours_t["median_s"]}

    # the thesis's input size, fp32 (bf16 is the slow kernel here, see BEFORE)
    _, _, big_step = model_and_step(ch, synthetic_batch(B, 192, 640), "fp32")
    results["steps"]["thesis_192x640/fp32"] = _timed(timeit, big_step, cores, B)
    # depth-network inference at the thesis's size, batch 1
    torch.manual_seed(0)
    model = ch4.build_model(ch).eval()
    image = synthetic_batch(1, 192, 640)["image"][:, 1]

    def infer():
        with torch.no_grad():
            model.to_depth(model.depth_outputs(image)[0].float())

    t = _timed(timeit, infer, cores, 1)
    results["inference"]["192x640/fp32"] = {**t, "fps": 1.0 / t["median_s"]}
    return results
