"""Chapter 4: the instance-aware model ("ours", ablations A1-A7) and the Insta-DM / ManyDepth-style baselines.

All are trained self-supervised on the same snippets (t-1, t, t+1 of the Eigen-Zhou training
split, left camera: the synthetic world's instance labels exist for camera 2 only) by the
generic :func:`~depthcast.training.fit` with the objective of
:mod:`depthcast.losses.reprojection`, on the budget of ``ch4.instance.train``. This module owns
the forward passes and the loss wiring:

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
set-up: decay 0.995) is what is saved and evaluated; the raw weights are kept beside it.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from depthcast.config import Ch4Config, Params
from depthcast.data.formats import synth_gt
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, parse_sequence, sequence_name, split_index
from depthcast.data.sequences import CH4, SnippetAugment, SnippetDataset
from depthcast.errors import UserError
from depthcast.experiments.ch4 import TrainValidation, _autocast  # the baseline's bf16 switch
from depthcast.io import atomic_write_json
from depthcast.losses.reprojection import ObjectiveOptions, self_supervised_loss
from depthcast.models.instance_depth import (VARIANTS, InstanceDepthModel, InstanceDepthOptions, mask_boxes,
                                             variant_options, warp_masks)
from depthcast.models.insta_dm import InstaDMModel, InstaDMOptions
from depthcast.models.manydepth import ManyDepthModel, ManyDepthOptions, consistency_loss
from depthcast.models.registry import DepthModel
from depthcast.training import WEIGHTS_NAME, fit

RUNS = Path("runs/ch4")
#: ``ours`` is the full model of tab:results, the ablation A7 (EfficientNet-b6 in the thesis)
OURS_VARIANT = "A7"
MODELS = ("ours", "insta_dm", "manydepth", *(v for v in VARIANTS if v != OURS_VARIANT))
EMA_NAME = "model.safetensors"          # the averaged weights replace the raw ones as *the* model
RAW_NAME = "raw_model.safetensors"
MODEL_INFO = "model.json"               # which model a run dir holds (read by the loader)
INSTANCE_ID_BASE = 1000                 # Cityscapes instanceIds: labelId * 1000 + track id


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


@dataclasses.dataclass
class Instances:
    """The instances of a batch's targets, padded to ``N``, and their masks in each source.

    ``masks`` (B, N, H, W) bool (disjoint), ``boxes`` (B, N, 4) pixels, ``valid`` (B, N),
    ``source_masks`` (B, S, N, H, W), ``source_valid`` (B, S, N) (the instance is visible there),
    ``ids`` (B, N) the instance ids (-1 for padding).
    """

    masks: torch.Tensor
    boxes: torch.Tensor
    valid: torch.Tensor
    source_masks: torch.Tensor
    source_valid: torch.Tensor
    ids: torch.Tensor


def instances_from_ids(target_ids: torch.Tensor, source_ids: torch.Tensor, n_max: int, min_pixels: int) -> Instances:
    """Instances from Cityscapes instance-id maps: ``target_ids`` (B, H, W), ``source_ids`` (B, S, H, W).

    Every id ``>= 1000`` (an instance of a "thing" class) with at least ``min_pixels`` pixels in
    the target is an instance; at most ``n_max`` per image, the largest first. Ids are unique per
    object and stable over time, so the source masks are the same id's pixels.
    """
    B = target_ids.shape[0]
    picked: list[torch.Tensor] = []
    for b in range(B):
        ids, counts = torch.unique(target_ids[b], return_counts=True)
        keep = (ids >= INSTANCE_ID_BASE) & (counts >= min_pixels)
        ids, counts = ids[keep], counts[keep]
        picked.append(ids[counts.argsort(descending=True, stable=True)][:n_max])
    N = max((len(p) for p in picked), default=0)
    chosen = torch.full((B, N), -1, dtype=torch.long, device=target_ids.device)
    for b, p in enumerate(picked):
        chosen[b, :len(p)] = p
    valid = chosen >= 0
    masks = (target_ids[:, None] == chosen[..., None, None]) & valid[..., None, None]
    source_masks = (source_ids[:, :, None] == chosen[:, None, :, None, None]) & valid[:, None, :, None, None]
    boxes = mask_boxes(masks.flatten(0, 1)).view(B, N, 4) if N else masks.new_zeros(B, 0, 4, dtype=torch.float32)
    return Instances(masks, boxes, valid, source_masks, source_masks.flatten(-2).any(-1), chosen)


# ---------------------------------------------------------------------------------- the models
def ours_options(cfg: Ch4Config, name: str) -> InstanceDepthOptions:
    """The options of ``ours`` (= A7) or ablation ``A1`` .. ``A7`` on the preset's base."""
    inst = cfg.instance
    try:
        base = InstanceDepthOptions.from_mapping(inst.ours)
    except (TypeError, ValueError) as err:
        raise ConfigurationError(f"ch4.instance.ours: {err}") from None
    variant = OURS_VARIANT if name == "ours" else name
    options = variant_options(base, variant)
    # the preset names what "a ResNet backbone" (A1) and "a larger backbone" (A7) are: overrides
    # of the base pyramid's options (backbone, weights, channels, repeats)
    over = {"A1": inst.resnet_fpn, "A7": inst.larger_fpn}.get(variant)
    if over is not None:
        try:
            options = dataclasses.replace(options, fpn=dataclasses.replace(base.fpn, **over), pose_fpn=None)
        except TypeError as err:
            raise ConfigurationError(f"ch4.instance.{'resnet' if variant == 'A1' else 'larger'}_fpn: {err}") from None
    return options


def build_model(cfg: Ch4Config, name: str) -> nn.Module:
    inst = cfg.instance
    if name == "insta_dm":
        return InstaDMModel(InstaDMOptions.from_mapping(inst.insta_dm))
    if name == "manydepth":
        return ManyDepthModel(ManyDepthOptions.from_mapping(inst.manydepth))
    if name == "ours" or name in VARIANTS:
        return InstanceDepthModel(ours_options(cfg, name))
    raise ConfigurationError(f"unknown chapter-4 instance-study model {name!r}; choose one of {', '.join(MODELS)}")


SOURCE_IS_EARLIER = (True, False)       # CH4's sources of the target: t-1, then t+1


def make_loss_fn(name: str, cfg: Ch4Config, segment: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None):
    """``loss_fn(model, batch)`` of model ``name`` (ours / A*, insta_dm, manydepth) for ``fit``.

    As in :func:`depthcast.experiments.ch4.make_loss_fn`, the first ``cfg.instance.automask_warmup``
    steps train without the auto-mask (``loss_fn.at_step`` is told the step), and the first
    ``cfg.instance.instance_warmup`` steps warp rigidly: the instance poses enter once the depth
    and the ego motion have a first shape (from the start, the instance head ran away in a pilot:
    translations 20x the camera's after 400 steps, and the depth on *static* points got worse
    than the median-scaled constant).
    """
    (target_offset,) = CH4.targets
    t = CH4.position(target_offset)
    s_pos = [CH4.position(o) for o in CH4.sources[target_offset]]
    options = ObjectiveOptions.from_config(cfg.loss)
    warmup_options = dataclasses.replace(options, automask=False)
    inst_cfg = cfg.instance
    steps_done = {"n": 0}

    def instances(batch) -> Instances:
        if "instance" in batch:
            ids = batch["instance"][:, :, 0]
            return instances_from_ids(ids[:, t], ids[:, s_pos], inst_cfg.max_instances, inst_cfg.min_instance_pixels)
        if segment is None:
            raise ConfigurationError("no instance ids in the batch and no segmenter given")
        return segment(batch["image"][:, t], batch["image"][:, s_pos])

    def loss_fn(model: nn.Module, batch: Mapping[str, Any]):
        net = model.module if hasattr(model, "module") else model
        images, K = batch["image"], batch["K"]
        aug = batch.get("image_aug", images)
        opts = warmup_options if steps_done["n"] < inst_cfg.automask_warmup else options
        target, sources = images[:, t], images[:, s_pos]
        with _autocast(cfg.precision, images.device):
            if name == "manydepth":
                out = model(aug[:, t], aug[:, s_pos], K, SOURCE_IS_EARLIER)
            else:
                inst = instances(batch)
                if name == "insta_dm":
                    both = inst.source_valid & inst.valid[:, None]
                    out = model(aug[:, t], aug[:, s_pos], K, inst.masks.float(), inst.source_masks.float(), both,
                                SOURCE_IS_EARLIER)
                else:
                    out = model(aug[:, t], aug[:, s_pos], inst.boxes, inst.valid)
        if name == "manydepth":
            mono = [d.float() for d in out.mono_disps]
            multi = [d.float() for d in out.multi_disps]
            l_mono, logs = self_supervised_loss(target, sources, mono, out.poses, K, net.to_depth, opts)
            l_multi, _ = self_supervised_loss(target, sources, multi, out.poses, K, net.to_depth, opts,
                                              exclude=out.inconsistent)
            l_cons = consistency_loss(net.to_depth(multi[0]), net.to_depth(mono[0]), out.inconsistent)
            logs = dict(logs, teacher=l_mono.detach(), consistency=l_cons.detach(),
                        inconsistent=out.inconsistent.float().mean())
            return l_mono + l_multi + l_cons, logs
        disps = [d.float() for d in out.disps]
        piecewise = name == "insta_dm" or net.options.piecewise
        extra = {}
        if piecewise and inst.masks.shape[1] > 0 and steps_done["n"] >= inst_cfg.instance_warmup:
            extra = dict(instance_masks=warp_masks(inst.masks, inst.valid),
                         instance_poses=out.instance_poses.transpose(1, 2).float())
        loss, logs = self_supervised_loss(target, sources, disps, out.ego_poses.float(), K, net.to_depth, opts,
                                          **extra)
        logs = dict(logs, instances=inst.valid.float().sum(1).mean())
        if extra:  # how far the instances move, relative to the camera (a runaway head shows here)
            t_inst = out.instance_poses[..., :3, 3].norm(dim=-1)[inst.valid].mean()
            logs["instance_to_ego_translation"] = (t_inst / out.ego_poses[..., :3, 3].norm(dim=-1).mean()).detach()
        return loss, logs

    loss_fn.at_step = lambda step: steps_done.update(n=step)
    return loss_fn


# ---------------------------------------------------------------------------------- predicting
def depth_predictor(model: nn.Module, name: str, frames: KittiFrames | None = None):
    """``(predict, input_offsets)`` for the evaluation: single-frame depth from ``I_t``, or, for
    ManyDepth, the multi-frame depth from ``(I_t-1, I_t)`` (it reads the test frames' intrinsics
    through ``frames``: the cost volume needs them)."""
    device = next(model.parameters()).device

    if name == "manydepth":
        if frames is None:
            raise ValueError("the ManyDepth predictor needs the KITTI frames (for the intrinsics)")

        def predict_multi(images: torch.Tensor, entries) -> torch.Tensor:
            K = torch.stack([torch.from_numpy(frames(sequence_name(e.folder, e.cam), e.frame)["K"]) for e in entries])
            previous, target = images[:, 0].to(device), images[:, 1].to(device)
            with torch.no_grad():
                out = model(target, previous[:, None].expand(-1, 2, -1, -1, -1), K.to(device), (True, True))
                return model.to_depth(out.multi_disps[0].float())
        return predict_multi, (-1, 0)

    def predict(images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return model.to_depth(model.depth_outputs(images[:, 0].to(device))[0].float())
    return predict, (0,)


# ---------------------------------------------------------------------------------- training
class WeightAverage:
    """EMA of the weights (``on_step_end``); on a resumed run it restarts from the resumed weights."""

    def __init__(self, model: nn.Module, decay: float):
        self.averaged = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)
        self.model = model

    def __call__(self, step: int, loss: float) -> None:
        self.averaged.update_parameters(self.model)


def train(params: Params, name: str, run_dir: Path | None = None, validate_every: int | None = None) -> dict[str, Any]:
    """Train ``name`` (``ours``, ``insta_dm``, ``manydepth``, ``A1`` .. ``A6``) into ``runs/ch4/<name>``."""
    from safetensors.torch import save_file

    cfg = params.ch4
    if name not in MODELS:
        raise ConfigurationError(f"unknown chapter-4 instance-study model {name!r}; choose one of {', '.join(MODELS)}")
    segment = None
    if cfg.instance.masks == "segmenter" and name != "manydepth":   # ManyDepth needs no instances
        from depthcast.experiments.ch4_masks import SegmenterInstances

        segment = SegmenterInstances(params)
    torch.manual_seed(params.seed)
    model = build_model(cfg, name)
    dataset = training_set(params, cfg, with_instances=name != "manydepth")
    train_cfg = cfg.instance.train
    decay_at = max(1, round(cfg.instance.lr_decay_at * train_cfg.max_steps))

    def scheduler(optimizer):
        return torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=[decay_at], gamma=0.1)

    run_dir = Path(run_dir or RUNS / name)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / MODEL_INFO, {"name": name, "variant": OURS_VARIANT if name == "ours" else name})
    loss_fn = make_loss_fn(name, cfg, segment)
    ema = WeightAverage(model, cfg.instance.ema_decay) if cfg.instance.ema_decay > 0 else None
    every = validate_every if validate_every is not None else max(train_cfg.checkpoint_every, 1)
    validation = TrainValidation(params)

    def validate(m: nn.Module) -> dict[str, float]:
        if not validation.images:
            return {}
        if name == "manydepth":  # the multi-frame net needs past frames: the curve follows its teacher
            return validation.score(lambda x: m.to_depth(m.teacher_decoder(m.teacher_encoder(x[:, 0]))[0].float()))
        return validation.score(depth_predictor(m, name)[0])

    start = time.perf_counter()
    metrics = fit(model, loss_fn, dataset, train_cfg, run_dir, seed=params.seed, scheduler_factory=scheduler,
                  validate=validate, validate_every=every, on_step_start=loss_fn.at_step,
                  on_step_end=ema)
    if ema is not None:
        save_file({k: v.detach().contiguous() for k, v in model.state_dict().items()}, str(run_dir / RAW_NAME))
        averaged = ema.averaged.module.state_dict()
        save_file({k: v.detach().contiguous() for k, v in averaged.items()}, str(run_dir / EMA_NAME))
    atomic_write_json(run_dir / "train_time.json", {
        "seconds": round(time.perf_counter() - start, 1), "steps": metrics["steps"] - metrics["resumed_from_step"],
        "torch_threads": torch.get_num_threads(), "ema_decay": cfg.instance.ema_decay})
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
    predict, offsets = depth_predictor(model, name, frames)
    return DepthModel(family=name, predict=predict, input_offsets=offsets)
