"""Chapter 4: the Monodepth2-style baseline, trained self-supervised on (synthetic) KITTI.

Thin composition of the depth kit: snippets of frames t-1, t, t+1 (``data.sequences.CH4``) from
the Eigen-Zhou training split, the Monodepth2-style family
(:class:`~depthcast.depthkit.monodepth.MonocularDepthPose` and its registered loss), the training
curve of :class:`~depthcast.depthkit.validation.TrainValidation`, and the generic
:func:`depthcast.training.fit`. This module builds, calls ``fit`` and writes the timing.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import torch

from depthcast import layout
from depthcast.config import Ch4Config, Params
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, split_index
from depthcast.data.sequences import CH4, SnippetAugment, SnippetDataset, SnippetSpec
from depthcast.depthkit.common import Objective, family_loss
from depthcast.depthkit.monodepth import MonocularDepthPose, MonocularLoss
from depthcast.depthkit.validation import TrainValidation, depth_predictor
from depthcast.losses.reprojection import ObjectiveOptions
from depthcast.models.registry import DepthModel
from depthcast.training import WEIGHTS_NAME, fit

__all__ = ["CH4", "MODELS", "RUNS", "MonocularDepthPose", "TrainValidation", "build_model", "depth_predictor",
           "load_monodepth2", "make_loss_fn", "train", "training_set"]

RUNS = layout.run_dir("ch4")
MODELS = ("monodepth2",)  # what `python -m depthcast train ch4 NAME` trains


def make_loss_fn(spec: SnippetSpec, options: ObjectiveOptions, precision: str, automask_warmup: int = 0
                 ) -> MonocularLoss:
    """The family's loss for ``fit`` (``loss.at_step`` goes to fit's ``on_step_start``): one target, its
    sources, the first ``automask_warmup`` steps without the auto-mask (see
    :class:`~depthcast.depthkit.common.Objective`: with GT depth given, the pose network's
    translation was still orthogonal to the true one after 300 steps with the mask, aligned after
    50 without)."""
    return MonocularLoss(Objective(spec, options, precision, automask_warmup))


def training_set(params: Params, cfg: Ch4Config, spec: SnippetSpec = CH4) -> SnippetDataset:
    """The Eigen-Zhou snippets of both cameras; with ``cfg.stereo`` each also carries the other camera."""
    frames = KittiFrames(params.data.root("kitti"), params.data.height, params.data.width)
    if cfg.stereo:
        spec = dataclasses.replace(spec, stereo=True)
    index = split_index(frames, TRAIN_SPLIT, spec)
    return SnippetDataset(index, spec, frames, augment=SnippetAugment() if cfg.augment else None, seed=params.seed,
                          load_stereo=frames.stereo if cfg.stereo else None)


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
    loss = family_loss(model, Objective(CH4, ObjectiveOptions.from_config(cfg.loss), cfg.precision,
                                        cfg.automask_warmup))
    metrics = fit(model, loss, dataset, cfg.train, run_dir, seed=params.seed, runtime=params.runtime,
                  scheduler_factory=scheduler, validate=TrainValidation(params), validate_every=every, on_step_start=loss.at_step)
    if int(os.environ.get("RANK", "0")) == 0:  # only rank 0 writes (as in fit)
        export_encoders(model, run_dir)
    return metrics


#: the trained baseline's encoders, in the layout ``models.encoders.Encoder`` reads (``weights=``):
#: the starting point of the instance-study models (``ch4.instance`` weights keys in the cpu preset)
DEPTH_ENCODER_NAME = "depth_encoder.safetensors"
POSE_ENCODER_NAME = "pose_encoder.safetensors"


def export_encoders(model: MonocularDepthPose, run_dir: Path) -> None:
    """Write the depth and pose encoders of ``model`` as stand-alone encoder weights files."""
    from safetensors.torch import save

    from depthcast.io import atomic_write

    for name, net in ((DEPTH_ENCODER_NAME, model.encoder.net), (POSE_ENCODER_NAME, model.pose.encoder.net)):
        state = {k: v.detach().contiguous() for k, v in net.state_dict().items()}
        atomic_write(Path(run_dir) / name, lambda f, state=state: f.write(save(state)))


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
