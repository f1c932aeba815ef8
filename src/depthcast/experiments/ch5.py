"""Chapter 5: self-supervised forecasting of depth and ego-motion (thesis "Video-to-depth forecasting").

Thin composition of the depth kit:

- **depth forecasting** (tab:depth-accuracy, tab:distance_filtred, tab:ablation): each entry of
  ``ch5.variants`` (the TAM forecaster "ours", ForecastMonodepth2, ablations (a)-(d)) is trained
  on the Eigen-Zhou snippets of :func:`depthcast.data.sequences.ch5` (context ``t-3 .. t``,
  target ``t+n``, frames without that context or future dropped) by the generic
  :func:`~depthcast.training.fit` with the family's loss (:mod:`depthcast.depthkit.forecast`), and
  evaluated by ``python -m depthcast evaluate`` against the GT of ``t+n``;
- **ego-motion forecasting** (tab:pose): the forecaster and a non-forecasting Monodepth2-style
  pose network, both trained on odometry sequences 00-08 (no leakage; from scratch, or with
  ``ch5.pose.warm_start`` from the weights the depth forecasters start from), scored by the
  ATE on 09 / 10 (:mod:`depthcast.evaluation.odometry`).

This module builds, calls ``fit`` and writes; it holds no loss and no metric.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from depthcast import layout
from depthcast.config import Ch5Config, Ch5VariantConfig, Params
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, split_index
from depthcast.data.odometry_frames import OdometryFrames, odometry_index
from depthcast.data.sequences import SnippetAugment, SnippetDataset, SnippetSpec, ch5, context_offsets
from depthcast.depthkit.common import Objective, family_loss
from depthcast.depthkit.forecast import Forecaster, build_forecaster, forecast_predictor
from depthcast.depthkit.monodepth import MonocularDepthPose
from depthcast.errors import UserError
from depthcast.io import atomic_write_json
from depthcast.losses.reprojection import ObjectiveOptions
from depthcast.models.encoders import read_state_dict
from depthcast.models.registry import DepthModel
from depthcast.training import WEIGHTS_NAME, fit

RUNS = layout.run_dir("ch5")
MODEL_INFO = "model.json"        # which variant a run dir holds (read by the loader)
#: tab:pose's trained rows: the forecaster, and a pose network that sees both frames of each step
POSE_MODELS = ("ours", "monodepth2")


class Ch5Error(UserError, ValueError):
    pass


def variant_config(cfg: Ch5Config, name: str) -> Ch5VariantConfig:
    if name not in cfg.variants:
        raise Ch5Error(f"unknown chapter-5 variant {name!r}; ch5.variants has {', '.join(cfg.variants)}")
    return cfg.variants[name]


def objective(cfg: Ch5Config, variant: Ch5VariantConfig, spec: SnippetSpec) -> Objective:
    """The thesis's objective with the variant's scales (ablation c) and auto-mask (ablation d)."""
    options = dataclasses.replace(ObjectiveOptions.from_config(cfg.loss), scales=variant.scales,
                                  automask=variant.automask)
    return Objective(spec, options, cfg.precision, cfg.automask_warmup)


def _dataset(index, spec: SnippetSpec, frames, cfg: Ch5Config, seed: int, what: str) -> SnippetDataset:
    if not index:
        raise Ch5Error(f"{what}: no snippet has the {len(spec.inputs)} context frames and the frame "
                       f"t+{spec.targets[0]} (horizon longer than the drives?)")
    return SnippetDataset(index, spec, frames, augment=SnippetAugment() if cfg.augment else None, seed=seed)


def training_set(params: Params, spec: SnippetSpec) -> SnippetDataset:
    """The Eigen-Zhou snippets of both cameras that have the whole context and the target frame."""
    frames = KittiFrames(params.data.root("kitti"), params.data.height, params.data.width)
    return _dataset(split_index(frames, TRAIN_SPLIT, spec), spec, frames, params.ch5, params.seed,
                    f"{params.data.kitti_root}/{TRAIN_SPLIT}")


def _train(params: Params, model: nn.Module, objective_: Objective, dataset: SnippetDataset, train_cfg,
           run_dir: Path, info: dict[str, Any]) -> dict[str, Any]:
    """``fit`` with the chapter's lr decay; writes ``model.json`` (what the loaders read) and the
    wall time of this invocation (a resumed run counts only what it trained)."""
    cfg = params.ch5
    decay_at = max(1, round(cfg.lr_decay_at * train_cfg.max_steps))

    def scheduler(optimizer):
        return torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=[decay_at], gamma=0.1)

    run_dir.mkdir(parents=True, exist_ok=True)
    if int(os.environ.get("RANK", "0")) == 0:
        atomic_write_json(run_dir / MODEL_INFO, info)
    loss = family_loss(model, objective_)
    return fit(model, loss, dataset, train_cfg, run_dir, seed=params.seed, runtime=params.runtime,
               scheduler_factory=scheduler, on_step_start=loss.at_step)


# ------------------------------------------------------------------------------ depth forecasting
#: the ``ch5.model`` keys naming the files a forecaster starts from
WEIGHT_KEYS = ("encoder_weights", "pose_weights", "decoder_weights", "pose_decoder_weights")


def build_model(params: Params, variant: Ch5VariantConfig, weights: bool = True) -> Forecaster:
    """The variant's forecaster at the network input size; ``weights=False``: every part from scratch
    (tab:pose's models, and before loading trained weights)."""
    cfg = params.ch5
    net = cfg.model if weights else cfg.model.model_copy(update=dict.fromkeys(WEIGHT_KEYS))
    return build_forecaster(net, variant, cfg.context, (params.data.height, params.data.width))


def train(params: Params, name: str, run_dir: Path | None = None) -> dict[str, Any]:
    """Train variant ``name`` of ``ch5.variants`` into ``runs/ch5/<name>``; returns fit's metrics."""
    cfg = params.ch5
    variant = variant_config(cfg, name)
    torch.manual_seed(params.seed)   # the initial weights
    model = build_model(params, variant)
    spec = ch5(variant.horizon, context=cfg.context)
    return _train(params, model, objective(cfg, variant, spec), training_set(params, spec), cfg.train,
                  Path(run_dir or RUNS / name), {"variant": name, "data": "kitti", **variant.model_dump()})


def _read_info(run_dir: Path) -> dict[str, Any]:
    info_path, weights = run_dir / MODEL_INFO, run_dir / WEIGHTS_NAME
    if not info_path.is_file() or not weights.is_file():
        raise FileNotFoundError(f"{run_dir}: no trained chapter-5 model (run its training stage first)")
    return json.loads(info_path.read_text())


def _load_weights(model: nn.Module, run_dir: Path) -> nn.Module:
    from safetensors.torch import load_file

    model.load_state_dict(load_file(run_dir / WEIGHTS_NAME))
    return model.eval()


def load_forecaster(run_dir: Path, params: Params) -> DepthModel:
    """The registry's loader for family ``ch5_forecaster``: the variant named in ``run_dir/model.json``,
    predicting ``D(t+n)`` from the context ending at the test frame."""
    run_dir = Path(run_dir)
    info = _read_info(run_dir)
    variant = Ch5VariantConfig(**{k: info[k] for k in Ch5VariantConfig.model_fields})
    model = _load_weights(build_model(params, variant, weights=False), run_dir)
    return DepthModel(family=f"ch5_{variant.family}", predict=forecast_predictor(model),
                      input_offsets=context_offsets(params.ch5.context), target_offset=variant.horizon)


# ------------------------------------------------------------------------------ ego-motion (tab:pose)
def pose_reference_spec(n: int) -> SnippetSpec:
    """The non-forecasting pose network's snippets: frame t warped from t-n and t+n (it sees both
    frames of each pair, so it is trained on the step the forecaster forecasts)."""
    return SnippetSpec(f"ch5_pose_reference_n{n}", inputs=(0,), targets=(0,), sources={0: (-n, n)})


def pose_variant(cfg: Ch5Config) -> Ch5VariantConfig:
    """The forecaster of tab:pose: ours (TAM, separate pose encoder, every scale, auto-mask) at the pose horizon."""
    return Ch5VariantConfig(family="tam", horizon=cfg.pose.horizon, tam=True, shared_encoder=False,
                            scales=cfg.loss.scales, automask=cfg.loss.automask)


def build_pose_model(params: Params, name: str, weights: bool = True) -> nn.Module:
    """``ours``: the TAM forecaster; ``monodepth2``: the kit's Monodepth2-style depth + pose pair.
    From scratch (thesis: "trained from scratch on the sequences 00-08"), or with
    ``ch5.pose.warm_start`` from the weights the depth forecasters start from; ``weights=False``:
    from scratch regardless (before loading trained weights)."""
    warm = weights and params.ch5.pose.warm_start
    if name == "ours":
        return build_model(params, pose_variant(params.ch5), weights=warm)
    if name == "monodepth2":
        net = params.ch4.model.model_copy(update={"encoder_weights": None, "pose_weights": None})
        model = MonocularDepthPose(net, scales=params.ch5.loss.scales)
        if warm:
            path = params.ch5.model.decoder_weights
            if path is None:
                raise Ch5Error("ch5.pose.warm_start needs ch5.model.decoder_weights: the trained Monodepth2-style "
                               "model whose weights start tab:pose's non-forecasting network")
            model.load_state_dict(read_state_dict(path))
        return model
    raise Ch5Error(f"unknown tab:pose model {name!r}; choose one of {', '.join(POSE_MODELS)}")


def train_pose(params: Params, name: str, run_dir: Path | None = None) -> dict[str, Any]:
    """Train tab:pose model ``name`` on the odometry training sequences into ``runs/ch5/pose_<name>``."""
    cfg = params.ch5
    torch.manual_seed(params.seed)
    model = build_pose_model(params, name)
    n = cfg.pose.horizon
    if name == "ours":
        variant = pose_variant(cfg)
        spec = ch5(n, context=cfg.context)
        objective_ = objective(cfg, variant, spec)
    else:
        spec = pose_reference_spec(n)
        objective_ = Objective(spec, ObjectiveOptions.from_config(cfg.loss), cfg.precision, cfg.automask_warmup)
    frames = OdometryFrames(params.data.root("kitti_odometry"), params.data.height, params.data.width)
    dataset = _dataset(odometry_index(frames, cfg.pose.train_sequences, spec), spec, frames, cfg, params.seed,
                       f"{params.data.kitti_odometry_root} sequences {cfg.pose.train_sequences}")
    return _train(params, model, objective_, dataset, cfg.pose.train, Path(run_dir or RUNS / f"pose_{name}"),
                  {"model": name, "data": "kitti_odometry", "horizon": n, "sequences": cfg.pose.train_sequences})


def load_pose_model(params: Params, name: str, run_dir: Path | None = None) -> nn.Module:
    run_dir = Path(run_dir or RUNS / f"pose_{name}")
    _read_info(run_dir)
    return _load_weights(build_pose_model(params, name, weights=False), run_dir)


def pose_step_predictor(params: Params, name: str, frames: OdometryFrames, run_dir: Path | None = None):
    """``step(sequence, ts) -> (len(ts), 4, 4)`` ``T_{t, t+n}`` (camera t+n -> camera t, what
    :func:`depthcast.metrics.pose.snippet_positions` chains) of the trained tab:pose model ``name``:
    the forecaster from the context ending at t; the non-forecasting network from the pair
    (I_t, I_{t+n}). Both networks give ``^{t+n}T_t``, inverted here."""
    from depthcast.geometry import pose_vec_to_matrix

    model = load_pose_model(params, name, run_dir)
    n, k = params.ch5.pose.horizon, params.ch5.context

    def images(sequence: str, offsets, ts) -> torch.Tensor:
        return torch.stack([torch.stack([torch.from_numpy(frames(sequence, t + o)["image"]).permute(2, 0, 1)
                                         for o in offsets]) for t in ts]).float() / 255

    def step(sequence: str, ts) -> torch.Tensor:
        with torch.no_grad():
            if name == "ours":
                _, (axis_angle, translation) = model(images(sequence, context_offsets(k), ts))
            else:
                pair = images(sequence, (0, n), ts)
                axis_angle, translation = model.pose(pair[:, 0], pair[:, 1])
        return pose_vec_to_matrix(axis_angle.double(), translation.double(), invert=True)

    return step
