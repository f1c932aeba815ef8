"""Chapter 6: STDepthFormer, video-to-video depth (thesis "Video-to-video future depth").

Thin composition of the depth kit: each entry of ``ch6.variants`` (the full model, E1 unshared
state predictor, E2 variational, E3 stereo-trained, the inference-only model) is trained on the
Eigen-Zhou snippets of :func:`depthcast.data.sequences.ch6` (context ``t-3 .. t``, targets and
their ``±1`` neighbours, so frames ``t-3 .. t+6``) by the generic :func:`~depthcast.training.fit`
with the family's loss (:mod:`depthcast.depthkit.stdepth`), and each of its ``scored`` targets is
evaluated by :func:`depthcast.evaluation.depth.evaluate` against the GT of ``t + tgt``
(``results/ch6/{metrics,per_image,samples}/<variant>/t<tgt>.*``). E2's hypotheses are compared
by :func:`vae_spread`.

This module builds, calls ``fit`` and writes; it holds no loss and no metric.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from depthcast.config import Ch6Config, Ch6VariantConfig, Params
from depthcast.data.kitti_frames import TEST_SPLIT, TRAIN_SPLIT, KittiFrames, split_index
from depthcast.data.sequences import SnippetAugment, SnippetDataset, SnippetSpec, ch6, context_offsets
from depthcast.depthkit.common import Objective, family_loss
from depthcast.depthkit.stdepth import STDepthFormer, stdepth_predictor
from depthcast.errors import UserError
from depthcast.io import atomic_write_json
from depthcast.losses.reprojection import ObjectiveOptions
from depthcast.models.registry import DepthModel
from depthcast.models.stdepthformer import VariationalStatePredictor
from depthcast.training import WEIGHTS_NAME, fit

RUNS = Path("runs/ch6")
RESULTS = Path("results/ch6")
MODEL_INFO = "model.json"        # which variant a run dir holds (read by the loader)


class Ch6Error(UserError, ValueError):
    pass


def variant_config(cfg: Ch6Config, name: str) -> Ch6VariantConfig:
    if name not in cfg.variants:
        raise Ch6Error(f"unknown chapter-6 variant {name!r}; ch6.variants has {', '.join(cfg.variants)}")
    return cfg.variants[name]


def snippet_spec(cfg: Ch6Config, variant: Ch6VariantConfig) -> SnippetSpec:
    """The thesis's snippets for the variant's targets; E3 also loads each target's other-camera frame."""
    return dataclasses.replace(ch6(variant.targets, context=cfg.context), stereo=variant.stereo)


def build_model(params: Params, variant: Ch6VariantConfig, weights: bool = True) -> STDepthFormer:
    """The variant at the network input size; ``weights=False``: no pretrained file is read
    (before loading trained weights)."""
    cfg = params.ch6
    net = cfg.model if weights else cfg.model.model_copy(update={"backbone_weights": None, "pose_weights": None})
    return STDepthFormer(net, variant, cfg.context, (params.data.height, params.data.width))


def training_set(params: Params, spec: SnippetSpec) -> SnippetDataset:
    """The Eigen-Zhou snippets of both cameras that have every frame ``t-3 .. t+6``."""
    cfg = params.ch6
    frames = KittiFrames(params.data.root("kitti"), params.data.height, params.data.width)
    index = split_index(frames, TRAIN_SPLIT, spec)
    if not index:
        raise Ch6Error(f"{params.data.kitti_root}/{TRAIN_SPLIT}: no snippet has the frames {spec.offsets}")
    return SnippetDataset(index, spec, frames, augment=SnippetAugment() if cfg.augment else None, seed=params.seed,
                          load_stereo=frames.stereo if spec.stereo else None)


def train(params: Params, name: str, run_dir: Path | None = None) -> dict[str, Any]:
    """Train variant ``name`` of ``ch6.variants`` into ``runs/ch6/<name>``; returns fit's metrics."""
    cfg = params.ch6
    variant = variant_config(cfg, name)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(params.seed)   # the initial weights
    model = build_model(params, variant)
    spec = snippet_spec(cfg, variant)
    objective = Objective(spec, ObjectiveOptions.from_config(cfg.loss), cfg.precision, cfg.automask_warmup)
    run_dir = Path(run_dir or RUNS / name)
    run_dir.mkdir(parents=True, exist_ok=True)
    rank0 = int(os.environ.get("RANK", "0")) == 0
    if rank0:
        atomic_write_json(run_dir / MODEL_INFO, {"variant": name, "data": "kitti", **variant.model_dump()})
    decay_at = max(1, round(cfg.lr_decay_at * cfg.train.max_steps))
    loss = family_loss(model, objective)
    start = time.perf_counter()
    metrics = fit(model, loss, training_set(params, spec), cfg.train, run_dir, seed=params.seed,
                  scheduler_factory=lambda opt: torch.optim.lr_scheduler.MultiStepLR(opt, [decay_at], gamma=0.1),
                  on_step_start=loss.at_step)
    if rank0:
        atomic_write_json(run_dir / "train_time.json", {
            "seconds": round(time.perf_counter() - start, 1), "steps": metrics["steps"] - metrics["resumed_from_step"],
            "torch_threads": torch.get_num_threads()})
    return metrics


def load_model(params: Params, name: str, run_dir: Path | None = None) -> tuple[STDepthFormer, Ch6VariantConfig]:
    """The trained variant ``name`` (eval mode) and its configuration as trained (``model.json``)."""
    from safetensors.torch import load_file

    run_dir = Path(run_dir or RUNS / name)
    info_path, weights = run_dir / MODEL_INFO, run_dir / WEIGHTS_NAME
    if not info_path.is_file() or not weights.is_file():
        raise FileNotFoundError(f"{run_dir}: no trained chapter-6 model (run train_ch6@{name} first)")
    info = json.loads(info_path.read_text())
    variant = Ch6VariantConfig(**{k: info[k] for k in Ch6VariantConfig.model_fields})
    model = build_model(params, variant, weights=False)
    model.load_state_dict(load_file(run_dir / WEIGHTS_NAME))
    return model.eval(), variant


def seed_noise(model: STDepthFormer, seed: int) -> None:
    """E2: a fixed noise source for the variational transitions, so evaluations reproduce."""
    for module in model.modules():
        if isinstance(module, VariationalStatePredictor):
            module.generator = torch.Generator().manual_seed(seed)


def depth_model(model: STDepthFormer, variant: Ch6VariantConfig, params: Params, target: int) -> DepthModel:
    """State ``D_{t+target}`` as the evaluation sees it: the context ending at the test frame in,
    scored against the GT of ``t + target``; the stereo-trained variant is metric (no median scaling)."""
    return DepthModel(family="ch6_stdepthformer", predict=stdepth_predictor(model, target, params.ch6.model.eval_min_depth),
                      input_offsets=context_offsets(params.ch6.context), median_scaling=not variant.stereo,
                      target_offset=target)


def evaluate_variant(params: Params, name: str, run_dir: Path | None = None, results: Path = Path("results")
                     ) -> dict[int, dict]:
    """Score every ``scored`` target of variant ``name``; E2 also measures its samples' spread."""
    from depthcast.evaluation.depth import evaluate

    torch.set_num_threads(params.ch6.threads)
    model, variant = load_model(params, name, run_dir)
    out = {}
    for target in variant.scored:
        seed_noise(model, params.seed)
        out[target] = evaluate(depth_model(model, variant, params, target), params, chapter="ch6",
                               name=f"{name}/t{target}", results=results)
    if variant.stereo and 0 in variant.scored:   # the stereo model's scale against the GT: what median scaling would do
        evaluate(dataclasses.replace(depth_model(model, variant, params, 0), median_scaling=True), params,
                 chapter="ch6", name=f"{name}/t0_median_scaled", results=results)
    if variant.state_predictor == "vae":
        atomic_write_json(results / "ch6" / "metrics" / name / "vae_spread.json",
                          vae_spread(model, params, max(variant.scored)))
    return out


def vae_spread(model: STDepthFormer, params: Params, target: int, images: int = 32) -> dict[str, Any]:
    """Do E2's hypotheses differ? ``ch6.vae_samples`` samples of ``D_{t+target}`` for the first
    ``images`` test snippets: the mean over pixels of the samples' standard deviation relative to
    their mean, and, for scale, the same spread of the depth over the pixels of one sample (a
    collapsed model has the first far below the second)."""
    cfg = params.ch6
    frames = KittiFrames(params.data.root("kitti"), params.data.height, params.data.width)
    spec = SnippetSpec("ch6_context", inputs=context_offsets(cfg.context), targets=(0,), sources={0: (-1,)})
    index = split_index(frames, TEST_SPLIT, spec)[:images]
    if not index:
        raise Ch6Error(f"{params.data.kitti_root}/{TEST_SPLIT}: no test frame has {cfg.context} context frames")
    dataset = SnippetDataset(index, spec, frames)
    seed_noise(model, params.seed)
    predict = stdepth_predictor(model, target, cfg.model.eval_min_depth)
    across_samples, across_pixels = [], []
    for i in tqdm(range(len(dataset)), desc=f"E2 samples of D(t+{target})", unit="image"):
        context = dataset[i]["image"][None, list(spec.input_positions)]
        depth = torch.cat([predict(context) for _ in range(cfg.vae_samples)])   # (S, 1, H, W)
        across_samples.append(float((depth.std(dim=0) / depth.mean(dim=0)).mean()))
        across_pixels.append(float(depth[0].std() / depth[0].mean()))
    return {"target": target, "samples": cfg.vae_samples, "images": len(index),
            "relative_std_across_samples": float(np.mean(across_samples)),
            "relative_std_across_pixels": float(np.mean(across_pixels))}
