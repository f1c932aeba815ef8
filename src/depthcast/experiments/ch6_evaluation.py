"""Chapter 6's evaluation: every scored state of a trained STDepthFormer variant on the KITTI test split.

``python -m depthcast ch6-evaluate NAME`` scores each ``scored`` target ``n`` of variant ``NAME``
with :func:`depthcast.evaluation.depth.evaluate` against the GT of ``t + n`` into
``results/ch6/{metrics,per_image,samples}/NAME/t<n>.*``; the stereo-trained variant (metric, no
median scaling) also as ``t0_median_scaled`` (its per-image median-scaling factors are its scale
against the GT); E2 also writes ``vae_spread.json`` (:func:`vae_spread`: do its samples differ?).

Does the error grow with the horizon (thesis 0.110 -> 0.165 from t to t+5)? For a variant that
scores D(t) and later states, its own D(t) is also scored against the GT of each later frame
(``t0_as_t<n>``: the present depth reused as the forecast), and ``horizon.json`` says how far each
state's map moves from D(t) (:func:`state_change`). Every state comes from one forward pass per
test batch (:class:`StateCache`).
"""

from __future__ import annotations

import dataclasses
import hashlib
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
from depthcast.depthkit.stdepth import STDepthFormer, predict_states, stdepth_predictor
from depthcast.experiments.ch6 import MODEL_INFO, RUNS, Ch6Error, build_model
from depthcast.io import atomic_write_json
from depthcast.layout import METRICS, PER_IMAGE, RESULTS, SAMPLES, evaluation_paths, result_dir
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


def evaluation_min_depth(model: STDepthFormer, variant: Ch6VariantConfig, params: Params) -> float:
    """The sigmoid's depth floor at evaluation: ``eval_min_depth`` (thesis 0.5) for the median-scaled
    models; the stereo-trained one keeps its training range, in which it learned metres (the
    thesis's evaluation range would divide its disparities by about 5)."""
    return model.min_depth if variant.stereo else params.ch6.model.eval_min_depth


class StateCache:
    """Every state of a test batch from one forward pass.

    :func:`~depthcast.evaluation.depth.evaluate` scores one state per pass over the test split, and
    the network gives all its states at once: the first pass computes them, the later ones (other
    states, or D(t) against a later GT) read them. The passes batch the test split alike, so a
    batch's pixels are its key.
    """

    def __init__(self, model: STDepthFormer, min_depth: float):
        self.model, self.min_depth = model, min_depth
        self.states: dict[bytes, dict[int, torch.Tensor]] = {}

    def predictor(self, target: int):
        if target not in self.model.targets:
            raise ValueError(f"this STDepthFormer outputs the states {self.model.targets}, not {target}")

        def predict(frames: torch.Tensor) -> torch.Tensor:
            key = hashlib.blake2b(frames.cpu().numpy().tobytes(), digest_size=16).digest()
            if key not in self.states:
                self.states[key] = {t: d.cpu() for t, d in predict_states(self.model, frames, self.min_depth).items()}
            return self.states[key][target]

        return predict


def depth_model(cache: StateCache, variant: Ch6VariantConfig, target: int, scored_at: int | None = None) -> DepthModel:
    """State ``D_{t+target}`` of the cache's model as the evaluation sees it: the context ending at
    the test frame in, scored against the GT of ``t + scored_at`` (default ``target``); the
    stereo-trained variant is metric (no median scaling)."""
    return DepthModel(family="ch6_stdepthformer", predict=cache.predictor(target),
                      input_offsets=context_offsets(cache.model.context), median_scaling=not variant.stereo,
                      target_offset=target if scored_at is None else scored_at)


def _evaluate_into(model: DepthModel, params: Params, variant: str, state: str, results: Path) -> dict:
    """:func:`depthcast.evaluation.depth.evaluate` of one state, its files moved to the chapter's
    layout ``results/ch6/<kind>/<variant>/<state>.*`` (``evaluate`` names files flat: it writes into
    a staging folder, then the metrics file moves last, so its presence still means "complete")."""
    from depthcast.evaluation.depth import evaluate

    staging = result_dir("ch6", root=results) / f".staging-{variant}"
    result = evaluate(model, params, chapter="ch6", name=state, results=staging)
    written = evaluation_paths("ch6", state, staging)
    for kind in (PER_IMAGE, SAMPLES, METRICS):
        final = result_dir("ch6", kind, results) / variant / written[kind].name
        final.parent.mkdir(parents=True, exist_ok=True)
        written[kind].replace(final)
    shutil.rmtree(staging)
    return result


def evaluate_variant(params: Params, name: str, run_dir: Path | None = None, results: Path = RESULTS
                     ) -> dict[int, dict]:
    """Score every ``scored`` target of variant ``name``; E2 also measures its samples' spread, E3
    its scale (the median-scaled evaluation's per-image factors)."""
    model, variant = load_model(params, name, run_dir)
    seed_noise(model, params.seed)
    cache = StateCache(model, evaluation_min_depth(model, variant, params))
    out = {}
    for target in variant.scored:
        out[target] = _evaluate_into(depth_model(cache, variant, target), params, name, f"t{target}", results)
    later = [n for n in variant.scored if n > 0]
    if 0 in variant.scored and later:   # the present depth reused as the forecast of each later frame
        for n in later:
            _evaluate_into(depth_model(cache, variant, 0, scored_at=n), params, name, f"t0_as_t{n}", results)
        atomic_write_json(result_dir("ch6", METRICS, results) / name / "horizon.json", state_change(cache, later))
    if variant.stereo and 0 in variant.scored:   # the stereo model's scale against the GT: what median scaling would do
        _evaluate_into(dataclasses.replace(depth_model(cache, variant, 0), median_scaling=True), params, name,
                       "t0_median_scaled", results)
    if variant.state_predictor == "vae":
        atomic_write_json(result_dir("ch6", METRICS, results) / name / "vae_spread.json",
                          vae_spread(model, params, max(variant.scored)))
    return out


def state_change(cache: StateCache, targets: list[int]) -> dict[str, Any]:
    """How far each later state's map moves from D(t): per test image, the mean over pixels of
    ``|D'_{t+n} - D'_t| / D'_t`` with each map divided by its median (the median-scaled evaluation
    cannot see a global scale change), then the mean over the images; also between consecutive
    scored states. Near 0: the state predictor leaves the map as it is."""
    def normalised(d: torch.Tensor) -> torch.Tensor:
        return d / d.flatten(1).median(dim=1).values.view(-1, 1, 1, 1)

    def mean_change(a: int, b: int) -> float:
        per_image = torch.cat([((normalised(s[b]) - normalised(s[a])).abs() / normalised(s[a])).flatten(1).mean(dim=1)
                               for s in cache.states.values()])
        return float(per_image.mean())

    steps = [0, *targets]
    return {"images": sum(next(iter(s.values())).shape[0] for s in cache.states.values()),
            "relative_change_from_t": {str(n): mean_change(0, n) for n in targets},
            "relative_change_from_previous": {f"{a}->{b}": mean_change(a, b) for a, b in zip(steps, steps[1:])}}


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
        # the context S times in one batch: every row draws its own noise
        depth = predict(context.repeat(cfg.vae_samples, 1, 1, 1, 1))   # (S, 1, H, W)
        across_samples.append(float((depth.std(dim=0) / depth.mean(dim=0)).mean()))
        across_pixels.append(float(depth[0].std() / depth[0].mean()))
    return {"target": target, "samples": cfg.vae_samples, "images": len(index),
            "relative_std_across_samples": float(np.mean(across_samples)),
            "relative_std_across_pixels": float(np.mean(across_pixels))}
