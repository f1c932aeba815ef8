"""Chapter 4: the instance-aware model ("ours", ablations A1-A7) and the Insta-DM / ManyDepth-style baselines.

All are trained self-supervised on the same snippets (t-1, t, t+1 of the Eigen-Zhou training
split, left camera: the synthetic world's instance labels exist for camera 2 only) by the
generic :func:`~depthcast.training.fit` with the objective of
:mod:`depthcast.losses.reprojection`, on the budget of ``ch4.instance.train``. Each family owns
its forward pass and its loss (:mod:`depthcast.depthkit`: ``instance``, ``manydepth``); this
module builds the model named on the command line, finds its loss, calls ``fit`` and writes
what the evaluation reads:

- **ours / A1-A7** (:class:`~depthcast.models.instance_depth.InstanceDepthModel`): ego pose and,
  with ``piecewise``, one pose per target instance; the sources are warped piece-wise rigidly
  (eq:iros_warping) with the instance masks.
- **Insta-DM-style** (:class:`~depthcast.models.insta_dm.InstaDMModel`): an object pose network
  on masked target / ego-warped source pairs with the instances matched across frames.
- **ManyDepth-style** (:class:`~depthcast.models.manydepth.ManyDepthModel`): the single-frame
  teacher's loss, the multi-frame network's loss outside the consistency mask, and the
  consistency loss inside it.

Instance masks (``ch4.instance.masks``): ``gt``, the renderer's instance ids (matched across
frames by their track id), or ``segmenter``, the thesis's set-up: the frozen Mask R-CNN of stage
``train_ch4_segmenter`` on every frame, matched across frames by mask IoU
(:mod:`depthcast.experiments.ch4_masks`). An exponential moving average of the weights (thesis
set-up: decay 0.995, ``fit(ema_decay=...)``, kept in the checkpoint) is what is saved and
evaluated; the raw weights are kept beside it.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from depthcast import layout
from depthcast.config import Ch4Config, Ch4VariantConfig, Params
from depthcast.data.formats import synth_gt
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, parse_sequence, sequence_name, split_index
from depthcast.data.sequences import CH4, SnippetAugment, SnippetDataset
from depthcast.depthkit import instance as _instance_losses  # noqa: F401  (registers ours' and Insta-DM's losses)
from depthcast.depthkit import manydepth as _manydepth_family  # noqa: F401  (registers ManyDepth's loss, predictor)
from depthcast.depthkit.common import FamilyLoss, Objective, family_loss
from depthcast.depthkit.instances import BatchInstances, Instances, instances_from_ids
from depthcast.depthkit.validation import TrainValidation, family_predictor
from depthcast.errors import UserError
from depthcast.io import atomic_write_json
from depthcast.losses.reprojection import ObjectiveOptions
from depthcast.models.instance_depth import InstanceDepthModel, InstanceDepthOptions
from depthcast.models.insta_dm import InstaDMModel, InstaDMOptions
from depthcast.models.manydepth import ManyDepthModel, ManyDepthOptions
from depthcast.models.registry import DepthModel
from depthcast.training import RAW_WEIGHTS_NAME, WEIGHTS_NAME, fit

__all__ = ["OURS_VARIANT", "ConfigurationError", "InstanceKittiFrames", "Instances",
           "build_model", "instances_from_ids", "load_trained", "make_loss", "ours_options", "train", "training_set",
           "variant"]

RUNS = layout.run_dir("ch4")
#: ``ours`` is the full model of tab:results, the ablation A7 (EfficientNet-b6 in the thesis)
OURS_VARIANT = "A7"
EMA_NAME = WEIGHTS_NAME                 # fit writes the averaged weights as *the* model
RAW_NAME = RAW_WEIGHTS_NAME             # and the raw ones beside them
MODEL_INFO = "model.json"               # which model a run dir holds (read by the loader)
SOURCE_IS_EARLIER = (True, False)       # CH4's sources of the target: t-1, then t+1


class ConfigurationError(UserError, ValueError):
    pass


# ---------------------------------------------------------------------------------- the data
class InstanceKittiFrames(KittiFrames):
    """KITTI frames plus the renderer's instance ids (``"instance"`` (H, W) int32, nearest-resized).

    Only camera 2 carries instance labels in the synthetic world; frames of other cameras (or of
    drives without ``synth_gt``) are refused with a clear message.
    """

    def __call__(self, sequence: str, frame: int) -> dict[str, Any]:
        out = super().__call__(sequence, frame)
        folder, cam = parse_sequence(sequence)
        drive = self.drive(folder)
        if cam != 2 or not synth_gt.has_synth_gt(drive.path):
            raise ConfigurationError(f"{sequence} frame {frame}: no instance labels (ch4.instance.masks = 'gt' "
                                     "needs the synthetic world's camera-2 labels; use 'segmenter' for real data)")
        ids = synth_gt.read_instance(drive.path, frame).astype(np.int32)
        out["instance"] = cv2.resize(ids, (self.width, self.height), interpolation=cv2.INTER_NEAREST)
        return out


def training_set(params: Params, cfg: Ch4Config, with_instances: bool = True) -> SnippetDataset:
    """The left-camera training snippets, with the renderer's instance ids when the masks are ``gt``."""
    cls = InstanceKittiFrames if with_instances and cfg.instance.masks == "gt" else KittiFrames
    frames = cls(params.data.root("kitti"), params.data.height, params.data.width)
    index = [(s, f) for s, f in split_index(frames, TRAIN_SPLIT, CH4) if parse_sequence(s)[1] == 2]
    return SnippetDataset(index, CH4, frames, augment=SnippetAugment() if cfg.augment else None, seed=params.seed)


# ---------------------------------------------------------------------------------- the models
def variant(cfg: Ch4Config, name: str) -> Ch4VariantConfig:
    """The ``ch4.variants`` entry of ``name`` (``A7`` is ``ours``); an unknown name is refused."""
    key = "ours" if name == OURS_VARIANT else name
    if key not in cfg.variants:
        raise ConfigurationError(f"unknown chapter-4 instance-study model {name!r}; choose one of "
                                 f"{', '.join(cfg.variants)} (params ch4.variants)")
    return cfg.variants[key]


def ours_options(cfg: Ch4Config, name: str) -> InstanceDepthOptions:
    """The options of an ``instance_depth`` variant (``ours`` = A7, ``A1`` .. ``A6``): the switches of
    ``ch4.variants.<name>`` on the preset's base ``ch4.instance.ours``."""
    inst, v = cfg.instance, variant(cfg, name)
    if v.family != "instance_depth":
        raise ConfigurationError(f"ch4.variants.{name} is of family {v.family}, not instance_depth")
    try:
        base = InstanceDepthOptions.from_mapping(inst.ours)
    except (TypeError, ValueError) as err:
        raise ConfigurationError(f"ch4.instance.ours: {err}") from None
    options = dataclasses.replace(base, ego_level=v.ego_level, shared_backbone=v.shared_backbone,
                                  piecewise=v.piecewise)
    # the preset names what "a ResNet backbone" (A1) and "a larger backbone" (A7) are: overrides
    # of the base pyramid's options (backbone, weights, channels, repeats); the pose pyramid goes
    # with the base one
    over = {"base": None, "resnet": ("resnet_fpn", inst.resnet_fpn), "larger": ("larger_fpn", inst.larger_fpn)}[v.pyramid]
    if over is not None:
        section, fields = over
        try:
            options = dataclasses.replace(options, fpn=dataclasses.replace(base.fpn, **fields), pose_fpn=None)
        except TypeError as err:
            raise ConfigurationError(f"ch4.instance.{section}: {err}") from None
    return options


def build_model(cfg: Ch4Config, name: str) -> nn.Module:
    inst, family = cfg.instance, variant(cfg, name).family
    if family == "insta_dm":
        return InstaDMModel(InstaDMOptions.from_mapping(inst.insta_dm))
    if family == "manydepth":
        return ManyDepthModel(ManyDepthOptions.from_mapping(inst.manydepth))
    return InstanceDepthModel(ours_options(cfg, name))


def make_loss(model: nn.Module, cfg: Ch4Config, segment=None) -> FamilyLoss:
    """The loss of ``model``'s family (registered in :mod:`depthcast.depthkit`) on CH4's snippets.

    The first ``cfg.instance.automask_warmup`` steps train without the auto-mask and the first
    ``cfg.instance.instance_warmup`` steps warp rigidly (``loss.at_step`` is told the step; see
    :mod:`depthcast.depthkit.instance`). Instances come from the batch's renderer ids or
    ``segment`` (the frozen segmenter, ``ch4.instance.masks: segmenter``).
    """
    inst = cfg.instance
    objective = Objective(CH4, ObjectiveOptions.from_config(cfg.loss), cfg.precision, inst.automask_warmup,
                          inst.instance_warmup, BatchInstances(inst.max_instances, inst.min_instance_pixels, segment))
    return family_loss(model, objective)


# ---------------------------------------------------------------------------------- training
def train(params: Params, name: str, run_dir: Path | None = None, validate_every: int | None = None) -> dict[str, Any]:
    """Train ``name``, an entry of ``ch4.variants`` (``ours``, ``A1`` .. ``A6``, ``insta_dm``, ``manydepth``
    in the presets), into ``runs/ch4/<name>``."""
    cfg = params.ch4
    if name == OURS_VARIANT or name not in cfg.variants:   # A7 is evaluated from ours's run, not trained apart
        raise ConfigurationError(f"unknown chapter-4 instance-study model {name!r}; choose one of "
                                 f"{', '.join(cfg.variants)} (params ch4.variants)")
    torch.manual_seed(params.seed)
    model = build_model(cfg, name)
    loss = make_loss(model, cfg)
    if loss.uses_instances and cfg.instance.masks == "segmenter":   # ManyDepth needs no instances
        from depthcast.experiments.ch4_masks import SegmenterInstances

        loss.objective.instances.segment = SegmenterInstances(params)   # (fit reseeds every RNG)
    dataset = training_set(params, cfg, with_instances=loss.uses_instances)
    train_cfg = cfg.instance.train
    decay_at = max(1, round(cfg.instance.lr_decay_at * train_cfg.max_steps))

    def scheduler(optimizer):
        return torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=[decay_at], gamma=0.1)

    run_dir = Path(run_dir or RUNS / name)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / MODEL_INFO, {"name": name, "variant": OURS_VARIANT if name == "ours" else name})
    every = validate_every if validate_every is not None else max(train_cfg.checkpoint_every, 1)
    # validation follows depth_outputs (ManyDepth: its single-frame teacher; the multi-frame net needs past frames)
    metrics = fit(model, loss, dataset, train_cfg, run_dir, seed=params.seed, runtime=params.runtime,
                  scheduler_factory=scheduler, validate=TrainValidation(params), validate_every=every, on_step_start=loss.at_step,
                  ema_decay=cfg.instance.ema_decay)
    return metrics


def load_trained(run_dir: Path, params: Params) -> DepthModel:
    """The registry's loader for family ``ch4_instance``: the model named in ``run_dir/model.json``
    with the (EMA) weights of ``run_dir/model.safetensors``."""
    from safetensors.torch import load_file

    run_dir = Path(run_dir)
    info_path, weights = run_dir / MODEL_INFO, run_dir / WEIGHTS_NAME
    if not info_path.is_file() or not weights.is_file():
        raise FileNotFoundError(f"{run_dir}: no trained chapter-4 model (run its training stage first)")
    name = json.loads(info_path.read_text())["name"]
    model = build_model(params.ch4, name)
    model.load_state_dict(load_file(weights))
    model.eval()
    frames = KittiFrames(params.data.root("kitti"), params.data.height, params.data.width)

    def intrinsics(entries) -> torch.Tensor:   # the test frames' K at the network size (ManyDepth's cost volume)
        return torch.stack([torch.from_numpy(frames(sequence_name(e.folder, e.cam), e.frame)["K"]) for e in entries])

    predict, offsets = family_predictor(model, intrinsics)
    return DepthModel(family=name, predict=predict, input_offsets=offsets)
