"""Chapter 6's evaluation: every scored state of a trained STDepthFormer variant on the KITTI test split.

``python -m depthcast ch6-evaluate NAME`` scores each ``scored`` target ``n`` of variant ``NAME``
with :func:`depthcast.evaluation.depth.evaluate` against the GT of ``t + n`` into
``results/ch6/{metrics,per_image,samples}/NAME/t<n>.*``; the stereo-trained variant (metric, no
median scaling) also as ``t0_median_scaled`` (its per-image median-scaling factors are its scale
against the GT); E2 also writes ``vae_spread.json`` (:func:`vae_spread`: do its samples differ?).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from depthcast.config import SINGLE_FRAME, Ch6VariantConfig, Params
from depthcast.data.kitti_frames import TEST_SPLIT, KittiFrames, split_index
from depthcast.data.sequences import SnippetDataset, SnippetSpec, context_offsets
from depthcast.depthkit.stdepth import STDepthFormer, stdepth_predictor
from depthcast.experiments.ch6 import MODEL_INFO, RUNS, Ch6Error, build_model
from depthcast.io import atomic_write_json
from depthcast.models.registry import DepthModel
from depthcast.models.stdepthformer import VariationalStatePredictor
from depthcast.training import WEIGHTS_NAME


def load_model(params: Params, name: str, run_dir: Path | None = None) -> tuple[STDepthFormer, Ch6VariantConfig]:
    """The trained variant ``name`` (eval mode) and its configuration as trained (``model.json``)."""
    from safetensors.torch import load_file

    run_dir = Path(run_dir or RUNS / name)
    info_path, weights = run_dir / MODEL_INFO, run_dir / WEIGHTS_NAME
    if not info_path.is_file() or not weights.is_file():
        stage = "train_ch6_single_frame" if name == SINGLE_FRAME else f"train_ch6@{name}"
        raise FileNotFoundError(f"{run_dir}: no trained chapter-6 model (run {stage} first)")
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
                      input_offsets=context_offsets(model.context), median_scaling=not variant.stereo,
                      target_offset=target)


def _evaluate_into(model: DepthModel, params: Params, variant: str, state: str, results: Path) -> dict:
    """:func:`depthcast.evaluation.depth.evaluate` of one state, its files moved to the chapter's
    layout ``results/ch6/<kind>/<variant>/<state>.*`` (``evaluate`` names files flat: it writes into
    a staging folder, then the metrics file moves last, so its presence still means "complete")."""
    from depthcast.evaluation.depth import evaluate, output_paths

    staging = results / "ch6" / f".staging-{variant}"
    result = evaluate(model, params, chapter="ch6", name=state, results=staging)
    written = output_paths("ch6", state, staging)
    for kind in ("per_image", "samples", "metrics"):
        final = results / "ch6" / kind / variant / written[kind].name
        final.parent.mkdir(parents=True, exist_ok=True)
        written[kind].replace(final)
    shutil.rmtree(staging)
    return result


def evaluate_variant(params: Params, name: str, run_dir: Path | None = None, results: Path = Path("results")
                     ) -> dict[int, dict]:
    """Score every ``scored`` target of variant ``name``; E2 also measures its samples' spread, E3
    its scale (the median-scaled evaluation's per-image factors)."""
    torch.set_num_threads(params.ch6.threads)
    model, variant = load_model(params, name, run_dir)
    out = {}
    for target in variant.scored:
        seed_noise(model, params.seed)
        out[target] = _evaluate_into(depth_model(model, variant, params, target), params, name, f"t{target}", results)
    if variant.stereo and 0 in variant.scored:   # the stereo model's scale against the GT: what median scaling would do
        _evaluate_into(dataclasses.replace(depth_model(model, variant, params, 0), median_scaling=True), params, name,
                       "t0_median_scaled", results)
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
    spec = SnippetSpec("ch6_context", inputs=context_offsets(model.context), targets=(0,), sources={0: (-1,)})
    index = split_index(frames, TEST_SPLIT, spec)[:images]
    if not index:
        raise Ch6Error(f"{params.data.kitti_root}/{TEST_SPLIT}: no test frame has {model.context} context frames")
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
