"""Chapter 6: STDepthFormer, video-to-video depth (thesis "Video-to-video future depth").

Thin composition of the depth kit: the single-frame model ``ch6.single_frame`` and each entry of
``ch6.variants`` (the full model, E1 unshared state predictor, E2 variational, E3 stereo-trained,
the inference-only model; with ``ch6.warm_start`` started from the single-frame one) is trained on the
Eigen-Zhou snippets of :func:`depthcast.data.sequences.ch6` (context ``t-3 .. t``, targets and
their ``±1`` neighbours, so frames ``t-3 .. t+6``) by the generic :func:`~depthcast.training.fit`
with the family's loss (:mod:`depthcast.depthkit.stdepth`), and each of its ``scored`` targets is
evaluated by :mod:`depthcast.experiments.ch6_evaluation` (a module of its own, so that the
training stages do not depend on the evaluation's code).

This module builds, calls ``fit`` and writes; it holds no loss and no metric.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from depthcast import layout
from depthcast.config import SINGLE_FRAME, Ch6Config, Ch6VariantConfig, Params
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, split_index
from depthcast.data.sequences import SnippetAugment, SnippetDataset, SnippetSpec, ch6
from depthcast.depthkit.common import Objective, family_loss
from depthcast.depthkit.stdepth import STDepthFormer, fit_stereo_scale
from depthcast.errors import UserError
from depthcast.io import atomic_write_json
from depthcast.losses.reprojection import ObjectiveOptions
from depthcast.training import WEIGHTS_NAME, fit

RUNS = layout.run_dir("ch6")
MODEL_INFO = "model.json"        # which variant a run dir holds (read by the loader)


class Ch6Error(UserError, ValueError):
    pass


def variant_config(cfg: Ch6Config, name: str) -> Ch6VariantConfig:
    """``ch6.variants[name]``, or ``ch6.single_frame`` for ``single_frame``."""
    if name == SINGLE_FRAME:
        return cfg.single_frame
    if name not in cfg.variants:
        raise Ch6Error(f"unknown chapter-6 variant {name!r}; ch6.variants has {', '.join(cfg.variants)} "
                       f"(and {SINGLE_FRAME!r} is ch6.single_frame)")
    return cfg.variants[name]


def warm_start(model: nn.Module, path: Path) -> dict[str, Any]:
    """Start ``model`` from the tensors of a trained STDepthFormer's weights file that have its
    names and shapes (from the single-frame model: the backbone, the spatio-temporal blocks'
    projections and Swin weights, the decoder, the pose network). The rest keeps its
    initialisation: the relative-position tables of the k-frame attention windows, the state
    predictors."""
    from safetensors.torch import load_file

    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: the single-frame model to start from is not trained (run "
                                f"train_ch6_single_frame first, or set ch6.warm_start: false)")
    own = model.state_dict()
    given = {k: v for k, v in load_file(path).items() if k in own and own[k].shape == v.shape}
    model.load_state_dict(given, strict=False)
    return {"from": str(path), "loaded": len(given), "kept": len(own) - len(given)}


def snippet_spec(cfg: Ch6Config, variant: Ch6VariantConfig) -> SnippetSpec:
    """The thesis's snippets for the variant's targets; E3 also loads each target's other-camera frame."""
    return dataclasses.replace(ch6(variant.targets, context=cfg.context_of(variant)), stereo=variant.stereo)


def build_model(params: Params, variant: Ch6VariantConfig, weights: bool = True) -> STDepthFormer:
    """The variant at the network input size; ``weights=False``: no pretrained file is read
    (before loading trained weights)."""
    cfg = params.ch6
    net = cfg.model if weights else cfg.model.model_copy(update={"backbone_weights": None, "pose_weights": None})
    return STDepthFormer(net, variant, cfg.context_of(variant), (params.data.height, params.data.width))


def training_set(params: Params, spec: SnippetSpec) -> SnippetDataset:
    """The Eigen-Zhou snippets of both cameras that have every frame of ``spec`` (``t-3 .. t+6``)."""
    cfg = params.ch6
    frames = KittiFrames(params.data.root("kitti"), params.data.height, params.data.width)
    index = split_index(frames, TRAIN_SPLIT, spec)
    if not index:
        raise Ch6Error(f"{params.data.kitti_root}/{TRAIN_SPLIT}: no snippet has the frames {spec.offsets}")
    return SnippetDataset(index, spec, frames, augment=SnippetAugment() if cfg.augment else None, seed=params.seed,
                          load_stereo=frames.stereo if spec.stereo else None)


def first_batches(dataset: SnippetDataset, snippets: int, batch_size: int) -> list[dict[str, Any]]:
    """The dataset's first ``snippets`` samples, collated in batches of ``batch_size``."""
    from torch.utils.data import default_collate

    items = [dataset[i] for i in range(min(snippets, len(dataset)))]
    return [default_collate(items[i:i + batch_size]) for i in range(0, len(items), batch_size)]


def train(params: Params, name: str, run_dir: Path | None = None, single_frame: Path = RUNS / SINGLE_FRAME
          ) -> dict[str, Any]:
    """Train variant ``name`` of ``ch6.variants`` (or the single-frame model) into ``runs/ch6/<name>``;
    with ``ch6.warm_start`` a variant starts from the single-frame model in ``single_frame`` (a
    stereo one then first gets its metric scale, :func:`~depthcast.depthkit.stdepth.fit_stereo_scale`).
    Returns fit's metrics."""
    cfg = params.ch6
    variant = variant_config(cfg, name)
    torch.manual_seed(params.seed)   # the initial weights
    model = build_model(params, variant)
    started = warm_start(model, Path(single_frame) / WEIGHTS_NAME) if cfg.warm_start and name != SINGLE_FRAME else None
    spec = snippet_spec(cfg, variant)
    schedule = cfg.train if variant.steps is None else cfg.train.model_copy(update={"max_steps": variant.steps})
    objective = Objective(spec, ObjectiveOptions.from_config(cfg.loss), cfg.precision,
                          round(cfg.automask_warmup_share * schedule.max_steps))
    loss = family_loss(model, objective)
    dataset = training_set(params, spec)
    stereo_scale = None
    if started is not None and variant.stereo:
        stereo_scale = fit_stereo_scale(model, loss, first_batches(dataset, cfg.stereo_scale.snippets,
                                                                   cfg.train.batch_size), cfg.stereo_scale.factors())
    run_dir = Path(run_dir or RUNS / name)
    run_dir.mkdir(parents=True, exist_ok=True)
    rank0 = int(os.environ.get("RANK", "0")) == 0
    if rank0:
        atomic_write_json(run_dir / MODEL_INFO, {"variant": name, "data": "kitti", **variant.model_dump(),
                                                 "warm_start": started,
                                                 **({"stereo_scale": stereo_scale} if stereo_scale else {})})
    decay_at = max(1, round(cfg.lr_decay_at * schedule.max_steps))
    return fit(model, loss, dataset, schedule, run_dir, seed=params.seed, runtime=params.runtime,
               scheduler_factory=lambda opt: torch.optim.lr_scheduler.MultiStepLR(opt, [decay_at], gamma=0.1),
               on_step_start=loss.at_step)
