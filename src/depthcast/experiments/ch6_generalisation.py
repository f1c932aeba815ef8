"""Chapter 6's generalisation study (thesis sec:generalization, fig:generalization_study).

``python -m depthcast ch6-generalise`` scores, without retraining, the chapter-6 models of
``ch6.generalisation.variants`` (the inference-only STDepthFormer, the single-frame Swin model)
and chapter 4's ManyDepth-style cost-volume model, with the median-scaled constant map as the
floor, on the shifted test sets of
:mod:`depthcast.evaluation.generalisation`: KITTI as trained (the reference), KITTI told
``f = focal_px`` with a centred principal point, the Cityscapes stand-in, and the RobotCar
traversals of ``weather``. Every model scores the same samples (the longest context decides which
frames have their past). Writes

- ``results/ch6/metrics/generalisation/<model>.json``: per set, the seven metrics over ``all``
  points and the image count;
- ``results/ch6/per_image/generalisation/<model>/<set>.csv``: the per-image rows the claims
  ledger pairs (C6.4).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tqdm import tqdm

from depthcast.config import GENERALISATION, Params
from depthcast.depthkit.manydepth import multi_frame_predictor
from depthcast.evaluation.depth import aggregate, per_image_csv
from depthcast.evaluation.generalisation import CityscapesSet, KittiIntrinsicsSet, RobotCarSet, ShiftedSet, score_set
from depthcast.experiments.ch6_evaluation import StateCache, depth_model, evaluation_min_depth, load_model
from depthcast.io import atomic_write_json, atomic_write_text
from depthcast.layout import METRICS, PER_IMAGE, RESULTS, result_dir, run_dir
from depthcast.metrics.depth import EvalProtocol
from depthcast.models.manydepth import ManyDepthModel, ManyDepthOptions
from depthcast.models.registry import DepthModel
from depthcast.training import WEIGHTS_NAME

COST_VOLUME = "manydepth"
COST_VOLUME_RUN = run_dir("ch4", "manydepth")   # chapter 4's ManyDepth-style model (train_ch4_instance@manydepth)
CONSTANT = "constant"


def cost_volume_model(params: Params, run_dir: Path = COST_VOLUME_RUN) -> DepthModel:
    """Chapter 4's ManyDepth-style model, its cost volume built with each sample's ``K`` (the
    intrinsics the set tells the model, not the drive's)."""
    from safetensors.torch import load_file

    weights = Path(run_dir) / WEIGHTS_NAME
    if not weights.is_file():
        raise FileNotFoundError(f"{weights}: no trained ManyDepth-style model (run train_ch4_instance@manydepth)")
    info = json.loads((Path(run_dir) / "model.json").read_text())
    if info.get("name") != COST_VOLUME:
        raise ValueError(f"{run_dir}/model.json: holds {info.get('name')!r}, not the ManyDepth-style model")
    model = ManyDepthModel(ManyDepthOptions.from_mapping(params.ch4.instance.manydepth))
    model.load_state_dict(load_file(weights))
    predict, offsets = multi_frame_predictor(model.eval(), lambda samples: torch.stack([s.K for s in samples]))
    return DepthModel(family=COST_VOLUME, predict=predict, input_offsets=offsets)


def constant_map() -> DepthModel:
    """The same depth everywhere: median-scaled per image, what a model that learned nothing scores
    on a set (chapter 4's ``train_mean_scaled`` reference on KITTI)."""
    return DepthModel(family=CONSTANT, predict=lambda frames: torch.ones(frames.shape[0], 1, *frames.shape[-2:]))


def models(params: Params) -> dict[str, DepthModel]:
    """The compared models, then the constant map as every set's floor."""
    out = {}
    for name in params.ch6.generalisation.variants:
        model, variant = load_model(params, name)
        if variant.targets != [0]:
            raise ValueError(f"ch6.generalisation.variants: {name!r} forecasts {variant.targets}; the study "
                             "compares depth inference (targets [0])")
        # the cache: KITTI told f = 1 px shows a model that does not read K the frames it has seen
        out[name] = depth_model(StateCache(model, evaluation_min_depth(model, variant, params)), variant, 0)
    out[COST_VOLUME] = cost_volume_model(params)
    out[CONSTANT] = constant_map()
    return out


def shifted_sets(params: Params, history: int) -> list[ShiftedSet]:
    cfg = params.ch6.generalisation
    kitti, gt = params.data.root("kitti"), params.eval.gt
    return [KittiIntrinsicsSet(kitti, gt, None, history), KittiIntrinsicsSet(kitti, gt, cfg.focal_px, history),
            CityscapesSet(params.data.root("cityscapes"), cfg.cityscapes_split, history),
            *(RobotCarSet(params.data.root("robotcar"), w, cfg.robotcar_intrinsics, history) for w in cfg.weather)]


def run(params: Params, results: Path = RESULTS, progress: bool = True) -> dict[str, dict]:
    """Score every model on every set; returns ``{model: {set: metrics of all points}}``."""
    from depthcast.training.distributed import choose_device

    compared = models(params)
    history = max(-min(m.input_offsets) for m in compared.values())
    sets = shifted_sets(params, history)
    protocol = EvalProtocol.from_config(params.eval)
    device = choose_device(params.runtime.device)
    h, w = params.data.height, params.data.width
    summary: dict[str, dict] = {}
    with tqdm(total=len(compared) * sum(len(s) for s in sets), desc="ch6 generalisation", unit="img",
              disable=not progress) as bar:
        for name, model in compared.items():
            rows = {}
            for shifted in sets:
                scores = score_set(model, shifted, protocol, h, w, device, params.eval.batch_size, bar.update)
                atomic_write_text(result_dir("ch6", PER_IMAGE, results) / GENERALISATION / name / f"{shifted.name}.csv",
                                  per_image_csv(scores))
                rows[shifted.name] = {"all": aggregate(scores, masks=False)["all"], "n_images": len(scores),
                                      "crop": shifted.crop}
            atomic_write_json(result_dir("ch6", METRICS, results) / GENERALISATION / f"{name}.json", {
                "sets": rows, "_meta": {"model": name, "family": model.family, "input_offsets": list(model.input_offsets),
                                        "history": history, "gt": params.eval.gt,
                                        "median_scaling": protocol.median_scaling and model.median_scaling}})
            summary[name] = {k: v["all"] for k, v in rows.items()}
    return summary
