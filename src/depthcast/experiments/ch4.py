"""Chapter 4: the Monodepth2-style baseline, trained self-supervised on (synthetic) KITTI.

Thin composition of the shared pieces: snippets of frames t-1, t, t+1 (``data.sequences.CH4``)
from the Eigen-Zhou training split, a timm encoder with the multi-scale depth decoder, a separate
pose network, and the objective of :mod:`depthcast.losses.reprojection`. The training loop is the
generic :func:`depthcast.training.fit`; this module owns only the forward pass and the loss.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from depthcast.config import Ch4Config, DepthNetConfig, Params
from depthcast.data.formats import synth_gt
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, parse_sequence, split_index
from depthcast.data.sequences import CH4, SnippetAugment, SnippetDataset, SnippetSpec
from depthcast.io import atomic_write_json
from depthcast.losses.reprojection import ObjectiveOptions, self_supervised_loss
from depthcast.metrics.depth import EvalProtocol, evaluate_image
from depthcast.models.depth_decoder import DepthDecoder, sigmoid_to_depth
from depthcast.models.encoders import Encoder
from depthcast.models.pose import PoseNet, pair_to_source_target
from depthcast.models.registry import DepthModel
from depthcast.training import WEIGHTS_NAME, fit

RUNS = Path("runs/ch4")
MODELS = ("monodepth2",)  # what `python -m depthcast train ch4 NAME` trains


class MonocularDepthPose(nn.Module):
    """Depth network (encoder + multi-scale decoder) and pose network, trained together."""

    def __init__(self, cfg: DepthNetConfig, scales: int = 4):
        super().__init__()
        self.encoder = Encoder(cfg.encoder, weights=cfg.encoder_weights)
        self.decoder = DepthDecoder(self.encoder.channels, cfg.decoder_channels, scales=scales)
        self.pose = PoseNet(cfg.pose_encoder, weights=cfg.pose_weights)
        self.min_depth, self.max_depth = cfg.min_depth, cfg.max_depth

    def depth_outputs(self, image: torch.Tensor) -> list[torch.Tensor]:
        """Sigmoid maps per scale, full resolution first."""
        return self.decoder(self.encoder(image))

    def to_depth(self, sigma: torch.Tensor) -> torch.Tensor:
        return sigmoid_to_depth(sigma, self.min_depth, self.max_depth)

    def forward(self, target: torch.Tensor, earlier: torch.Tensor, later: torch.Tensor):
        """Depth outputs of ``target`` and poses of the (earlier, later) pairs, all pairs in one batch."""
        return self.depth_outputs(target), self.pose(earlier, later)


def _autocast(precision: str, device: torch.device):
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def make_loss_fn(spec: SnippetSpec, options: ObjectiveOptions, precision: str, automask_warmup: int = 0):
    """``loss_fn(model, batch)`` for :func:`~depthcast.training.fit`: one target, its sources.

    With ``automask_warmup = n`` the first n steps train without the auto-mask (fit reports the
    step through ``loss_fn.at_step``). From near-identity initial poses the mask keeps only the
    pixels that the current, random motion happens to explain, and on our low-texture street the
    pose network stays on that wrong motion (measured: with GT depth given, its translation is
    still orthogonal to the true one after 300 steps with the mask, aligned after 50 without).
    """
    (target_offset,) = spec.targets
    sources = spec.sources[target_offset]
    t = spec.position(target_offset)
    s_pos = [spec.position(o) for o in sources]

    def loss_fn(model: nn.Module, batch: Mapping[str, Any]):
        images = batch["image"]
        aug = batch.get("image_aug", images)  # the networks see jittered frames, the loss the originals
        B = images.shape[0]
        earlier = torch.cat([aug[:, min(p, t)] for p in s_pos])
        later = torch.cat([aug[:, max(p, t)] for p in s_pos])
        with _autocast(precision, images.device):
            disps, (axis_angle, translation) = model(aug[:, t], earlier, later)
        disps = [d.float() for d in disps]
        T = torch.stack([pair_to_source_target(axis_angle[i * B:(i + 1) * B].float(),
                                               translation[i * B:(i + 1) * B].float(), o < target_offset)
                         for i, o in enumerate(sources)], dim=1)
        to_depth = (model.module if hasattr(model, "module") else model).to_depth
        opts = warmup_options if steps_done["n"] < automask_warmup else options
        return self_supervised_loss(images[:, t], images[:, s_pos], disps, T, batch["K"], to_depth, opts)

    steps_done = {"n": 0}
    warmup_options = dataclasses.replace(options, automask=False)
    loss_fn.at_step = lambda step: steps_done.update(n=step)
    return loss_fn


def training_set(params: Params, cfg: Ch4Config, spec: SnippetSpec = CH4) -> SnippetDataset:
    frames = KittiFrames(params.data.root("kitti"), params.data.height, params.data.width)
    index = split_index(frames, TRAIN_SPLIT, spec)
    return SnippetDataset(index, spec, frames, augment=SnippetAugment() if cfg.augment else None, seed=params.seed)


class TrainValidation:
    """AbsRel & co. during training, on GT-carrying frames of the *training* drives.

    The self-supervised loss never sees depth, so these frames are fair for a convergence curve,
    and the test split stays untouched until the final evaluation. Dense synthetic GT inside the
    Garg crop, median scaling: the protocol of DESIGN §5.
    """

    def __init__(self, params: Params, n_images: int = 48):
        root = params.data.root("kitti")
        frames = KittiFrames(root, params.data.height, params.data.width)
        index = split_index(frames, TRAIN_SPLIT, CH4)
        index = [(s, f) for s, f in index if s.endswith("image_02")]
        picks = np.linspace(0, len(index) - 1, min(n_images, len(index))).round().astype(int)
        self.images, self.gts = [], []
        for i in sorted(set(picks.tolist())):
            sequence, frame = index[i]
            folder, cam = parse_sequence(sequence)
            drive = frames.drive(folder)
            if not synth_gt.has_synth_gt(drive.path):
                continue  # real KITTI: no dense GT on training drives; validation stays empty
            self.images.append(torch.from_numpy(frames(sequence, frame)["image"]).permute(2, 0, 1).float() / 255)
            self.gts.append(torch.from_numpy(synth_gt.read_dense_depth(drive.path, frame, cam)))
        self.protocol = EvalProtocol.from_config(params.eval)

    def score(self, predict: Callable[[torch.Tensor], torch.Tensor]) -> dict[str, float]:
        scores: list[dict[str, float]] = []
        for k in range(0, len(self.images), 16):
            depth = predict(torch.stack(self.images[k:k + 16])[:, None])
            for j, gt in enumerate(self.gts[k:k + 16]):
                pred = torch.nn.functional.interpolate(1 / depth[j:j + 1], size=gt.shape, mode="bilinear",
                                                       align_corners=False)[0, 0]
                scores.append(evaluate_image(gt, 1 / pred, self.protocol)["all"])
        return {m: float(np.mean([s[m] for s in scores])) for m in ("abs_rel", "rmse", "a1")}

    def __call__(self, model: nn.Module) -> dict[str, float]:
        return self.score(depth_predictor(model)) if self.images else {}

    def constant_reference(self) -> dict[str, float]:
        """The same frames scored for a constant map (median-scaled: each image's GT median)."""
        return self.score(lambda frames: torch.ones(frames.shape[0], 1, *frames.shape[-2:])) if self.images else {}


def depth_predictor(model: MonocularDepthPose) -> Callable[[torch.Tensor], torch.Tensor]:
    """``frames (B, 1, 3, H, W) -> depth (B, 1, H, W)`` from the full-resolution output."""
    device = next(model.parameters()).device

    def predict(frames: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return model.to_depth(model.depth_outputs(frames[:, 0].to(device))[0]).float()

    return predict


def build_model(cfg: Ch4Config) -> MonocularDepthPose:
    return MonocularDepthPose(cfg.model, scales=cfg.loss.scales)


def train(params: Params, name: str = "monodepth2", cfg: Ch4Config | None = None,
          run_dir: Path | None = None, validate_every: int | None = None) -> dict[str, Any]:
    """Train the Monodepth2-style baseline into ``runs/ch4/<name>``; returns fit's metrics."""
    if cfg is None and name not in MODELS:
        raise ValueError(f"unknown chapter-4 model {name!r}; choose one of {', '.join(MODELS)}")
    cfg = cfg or params.ch4
    torch.manual_seed(params.seed)  # the initial weights
    model = build_model(cfg)
    dataset = training_set(params, cfg)
    steps = cfg.train.max_steps
    decay_at = max(1, round(cfg.lr_decay_at * steps))

    def scheduler(optimizer):
        return torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=[decay_at], gamma=0.1)

    every = validate_every if validate_every is not None else max(cfg.train.checkpoint_every, 1)
    run_dir = Path(run_dir or RUNS / name)
    start = time.perf_counter()
    loss_fn = make_loss_fn(CH4, ObjectiveOptions.from_config(cfg.loss), cfg.precision, cfg.automask_warmup)
    metrics = fit(model, loss_fn, dataset, cfg.train, run_dir, seed=params.seed, scheduler_factory=scheduler,
                  validate=TrainValidation(params), validate_every=every, on_step_start=loss_fn.at_step)
    # wall time of this invocation (a resumed run counts only what it trained), for the closing notes
    atomic_write_json(run_dir / "train_time.json", {
        "seconds": round(time.perf_counter() - start, 1), "steps": metrics["steps"] - metrics["resumed_from_step"],
        "torch_threads": torch.get_num_threads()})
    return metrics


def load_monodepth2(run_dir: Path, params: Params) -> DepthModel:
    """The registry's loader for family ``monodepth2`` (weights from ``run_dir/model.safetensors``)."""
    from safetensors.torch import load_file

    path = Path(run_dir) / WEIGHTS_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no trained weights (run the training stage first)")
    model = build_model(params.ch4)
    model.load_state_dict(load_file(path))
    model.eval()
    return DepthModel(family="monodepth2", predict=depth_predictor(model))
