"""Chapter 4's diagnosis, the short trainings: one change each against the study's ``ours`` (= A7).

The evaluation-only probes (``python -m depthcast ch4-diagnose MODEL``,
:mod:`depthcast.evaluation.instance_diagnosis`) found the instance pose head predicting the same
object translation, about ten times the true one, for parked and moving objects alike and for
still inputs (every source the target itself): its output does not read the images. Its output
layer starts at PyTorch's random initialisation, so every object starts with a random rigid motion
(~0.02 units, i.e. metres at the chapter's ~480 m per unit) that the 75 steps with instance poses
never undo. Each arm below trains ``ours`` exactly as its stage does (``ch4_instance.train``, the
cpu preset, same seed and steps) with one change, then scores the test split (AbsRel / Sq Rel on
all, static and dynamic points) and runs the probes.

Arms:

- ``zero_instance_motion``: the instance head's output layer starts at zero, so every object
  starts at the identity motion (the rigid model) and moves only as far as the loss asks;
- ``longer_training``: three times the steps (450), so that the head has 375 steps with instance
  poses instead of 75;
- ``no_box_embedding``: the instance tokens without the embedding of their box (an addition of ours);
- ``no_masking``: auto-mask and min-reprojection off (the thesis's chapter-4 objective has
  neither): with them, a pixel that the object pose warps badly can drop out of the loss, and the
  head gets no gradient from it.

The departures from the thesis's recipe that the README lists, one arm each (the thesis's value in
place of the ``cpu`` preset's):

- ``thesis_lr``: lr 1e-4 (decayed ×0.1 at the same 75 %) instead of 2e-4; ``thesis_lr_seed1`` /
  ``_seed2`` the same under the study's replicate seeds, to pair with its replicates of ours;
- ``thesis_ema``: EMA decay 0.995 instead of 0.95;
- ``thesis_head_widths``: the thesis's head widths on the same ResNet-18 backbone: a 256-channel
  pyramid and ego head, 512-d instance tokens, 8 heads, a 2048-wide feed-forward, 3 + 3 layers;
- ``segmenter_masks``: the frozen segmenter's instances (``ch4.instance.masks: segmenter``, the
  thesis's set-up) instead of the renderer's masks;
- ``input_96x320``: the study's networks at the rendered 96 × 320 instead of 64 × 192 (the
  encoders still come from the baseline trained at 64 × 192).

And the issue's remaining short trainings:

- ``no_depth_gradient_in_masks``: the instance-warp branch trains the poses only: no depth
  gradient inside the target's instance masks once the instance poses warp;
- ``object_translation_penalty``: 0.01 x mean ||t_o|| / ||t_ego|| added to the loss;
- ``moving_instances_only``: an oracle of mask selection: only the renderer's moving objects are
  instances (parked cars warp with the camera), bounding what a better choice of masks can give;
- ``own_boxes_in_sources``: each source pooled with the instance's own box there instead of the
  target's (the thesis's proposals are per frame); training, evaluation and probes alike.

Run: ``python -m depthcast bench ch4_diagnosis`` (3-10 minutes per arm on two threads); runs
under ``runs/bench/ch4_diagnosis/`` are reused, ``DEPTHCAST_DIAGNOSIS_ONLY=name[,name...]`` runs
those arms and keeps the others' recorded rows. The study's own ``ours`` (its stage's metrics and
``results/ch4/diagnosis/ours.json``) is the row each arm is compared with.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file
from torch import nn

from depthcast.bench import load_module, selected_arms
from depthcast.config import load_params
from depthcast.data.formats import synth_gt
from depthcast.data.kitti_frames import parse_sequence
from depthcast.depthkit.common import unwrap
from depthcast.depthkit.instance import InstanceDepthLoss
from depthcast.evaluation import instance_diagnosis
from depthcast.evaluation.depth import evaluate
from depthcast.experiments import ch4_instance as ci
from depthcast.models.instance_depth import InstanceDepthModel

instance_head_probe = load_module(Path(__file__).with_name("ch4_instance_head.py"))   # its own_boxes: each frame's box of each instance

RUNS = Path("runs/bench/ch4_diagnosis")
MODEL = "ours"


def zero_instance_motion(model: torch.nn.Module) -> None:
    """Identity initial object motions: the instance pose head's output layer at zero."""
    if not isinstance(model, InstanceDepthModel):
        raise TypeError(f"{type(model).__name__} has no instance pose head")
    torch.nn.init.zeros_(model.instance_head.out.weight)
    torch.nn.init.zeros_(model.instance_head.out.bias)


def longer_training(params):
    """Three times the study's steps (450 of batch 4), the warm-ups unchanged: 375 steps with instance poses."""
    inst = params.ch4.instance
    longer = inst.model_copy(update=dict(train=inst.train.model_copy(update=dict(max_steps=3 * inst.train.max_steps))))
    return params.model_copy(update=dict(ch4=params.ch4.model_copy(update=dict(instance=longer))))


def no_masking(params):
    """The thesis's chapter-4 objective: no auto-mask and no min-reprojection (the mean over the sources),
    so that no pixel of an object can leave the loss."""
    loss = params.ch4.loss.model_copy(update=dict(automask=False, min_reprojection=False))
    return params.model_copy(update=dict(ch4=params.ch4.model_copy(update=dict(loss=loss))))


def no_box_embedding(params):
    """The instance tokens without the embedding of their normalised box (not in the thesis): only the
    pooled features and the frame embedding."""
    inst = params.ch4.instance
    ours = dict(inst.ours, instance=dict(inst.ours.get("instance", {}), box_embedding=False))
    return params.model_copy(update=dict(ch4=params.ch4.model_copy(update=dict(
        instance=inst.model_copy(update=dict(ours=ours))))))


def _instance_study(params, **changes):
    """``params`` with ``ch4.instance`` fields replaced."""
    inst = params.ch4.instance.model_copy(update=changes)
    return params.model_copy(update=dict(ch4=params.ch4.model_copy(update=dict(instance=inst))))


def thesis_lr(params):
    """The thesis's learning rate, 1e-4 (the preset's 2e-4), decayed x0.1 at the same 75 % of the steps."""
    inst = params.ch4.instance
    return _instance_study(params, train=inst.train.model_copy(update=dict(lr=1e-4)))


def thesis_lr_under_seed(seed: int):
    """``thesis_lr`` under another seed, to pair with the study's replicate of ours under that seed
    (``train_ch4_replicate@ours-<seed>``: the same training at lr 2e-4)."""
    def change(params):
        return thesis_lr(params).model_copy(update=dict(seed=seed))
    change.__doc__ = f"{thesis_lr.__doc__} Seed {seed}, paired with the study's replicate ours_seed{seed}."
    return change


def thesis_ema(params):
    """The thesis's weight EMA, decay 0.995 (the preset's 0.95)."""
    return _instance_study(params, ema_decay=0.995)


def thesis_head_widths(params):
    """The thesis's head widths on the preset's ResNet-18: 256-channel pyramid and ego head, 512-d
    instance tokens with 8 heads, a 2048-wide feed-forward and 3 + 3 layers (the preset: 128 / 64
    channels, 128-d, 4 heads, 256, 2 + 2)."""
    inst = params.ch4.instance
    ours = dict(inst.ours, ego_width=256,
                instance=dict(inst.ours.get("instance", {}), d_model=512, heads=8, ffn=2048,
                              encoder_layers=3, decoder_layers=3))
    return _instance_study(params, ours=ours, larger_fpn=dict(inst.larger_fpn, channels=256))


def segmenter_masks(params):
    """The thesis's set-up for the instances: the frozen segmenter (stage train_ch4_segmenter) on every
    frame, matched across frames by mask IoU, instead of the renderer's masks."""
    return _instance_study(params, masks="segmenter")


def input_96x320(params):
    """The study's networks at the rendered 96 x 320 (the preset's 64 x 192), training and test; the
    encoders still start from the baseline trained at 64 x 192."""
    return params.model_copy(update=dict(data=params.data.model_copy(update=dict(height=96, width=320))))


class DepthFrozenInMasks(InstanceDepthLoss):
    """No depth gradient inside the target's instance masks once the instance poses warp: there the
    photometric error trains the poses only (the depth of an object cannot absorb a wrong motion)."""

    def forward(self, model, aug, K, t, s_pos, earlier, inst):
        out = super().forward(model, aug, K, t, s_pos, earlier, inst)
        if self.step < self.objective.instance_warmup or inst.masks.shape[1] == 0:
            return out
        inside = (inst.masks & inst.valid[..., None, None]).any(1, keepdim=True).float()   # (B, 1, H, W)
        disps = []
        for d in out.disps:
            m = F.interpolate(inside, size=d.shape[-2:], mode="nearest").bool()
            disps.append(torch.where(m, d.detach(), d))
        return dataclasses.replace(out, disps=disps)


class ObjectTranslationPenalty(InstanceDepthLoss):
    """Adds ``WEIGHT`` x mean ||t_o|| / ||t_ego|| over the valid instances (the object's own translation
    relative to the camera's, the ego term detached) once the instance poses warp."""

    WEIGHT = 0.01   # one untuned value: a ratio of 1 then costs about a third of the photometric loss

    def forward(self, model, aug, K, t, s_pos, earlier, inst):
        self._last = (super().forward(model, aug, K, t, s_pos, earlier, inst), inst)
        return self._last[0]

    def loss(self, model, batch):
        loss, logs = super().loss(model, batch)
        out, inst = self._last
        if self.step >= self.objective.instance_warmup and bool(inst.valid.any()):
            t_obj = out.instance_poses[..., :3, 3].norm(dim=-1)                      # (B, N, S)
            t_ego = out.ego_poses[..., :3, 3].norm(dim=-1).detach().clamp_min(1e-6)  # (B, S)
            ratio = (t_obj / t_ego[:, None])[inst.valid].mean()
            loss = loss + self.WEIGHT * ratio
            logs = dict(logs, object_to_ego_penalty=ratio.detach())
        return loss, logs


class MovingInstanceFrames(ci.InstanceKittiFrames):
    """The oracle of mask selection: only the renderer's moving objects keep their instance ids, so
    parked cars warp rigidly with the camera and only moving ones get a pose of their own."""

    def __call__(self, sequence: str, frame: int) -> dict:
        out = super().__call__(sequence, frame)
        folder, _ = parse_sequence(sequence)
        moving = synth_gt.read_dynamic(self.drive(folder).path, frame).astype(np.uint8)
        moving = cv2.resize(moving, (self.width, self.height), interpolation=cv2.INTER_NEAREST).astype(bool)
        out["instance"] = np.where(moving, out["instance"], 0)
        return out


class OwnBoxPooling(nn.Module):
    """The instance head's ROI pooling with each frame's own box of each instance (``frame_boxes``,
    ``(B, s+1, N, 4)``, set by :class:`OwnBoxLoss` before every forward) in place of the target's box in
    every frame; the given boxes where none are set (an image without instances)."""

    def __init__(self, roi: nn.Module):
        super().__init__()
        self.roi = roi
        self.frame_boxes: torch.Tensor | None = None

    def forward(self, feats, boxes: list[torch.Tensor], sizes):
        own = self.frame_boxes
        if own is not None and own.shape[2] == boxes[0].shape[0]:
            B = own.shape[0]
            boxes = [own[i % B, i // B] for i in range(len(boxes))]   # the head's frame-major order
        return self.roi(feats, boxes, sizes)


def own_box_pooling(model: torch.nn.Module) -> None:
    """Each source's ROI features pooled with the instance's own box in that source (the box of its
    mask there; the target's box where it is not visible) instead of the target's box; the box
    embedding stays the target's."""
    if not isinstance(model, InstanceDepthModel):
        raise TypeError(f"{type(model).__name__} has no instance pose head")
    model.instance_head.roi = OwnBoxPooling(model.instance_head.roi)


class OwnBoxLoss(InstanceDepthLoss):
    """Hands every forward's own boxes to :class:`OwnBoxPooling` (padding keeps the head's 1-pixel box)."""

    def forward(self, model, aug, K, t, s_pos, earlier, inst):
        own = instance_head_probe.own_boxes(inst)
        pad = own.new_tensor([0.0, 0.0, 1.0, 1.0])
        unwrap(model).instance_head.roi.frame_boxes = torch.where(inst.valid[:, None, :, None], own, pad)
        return super().forward(model, aug, K, t, s_pos, earlier, inst)


class Arm(NamedTuple):   # (not a dataclass: the bench runner loads this file outside sys.modules)
    """One change to the study's ours; ``None``: as its stage trains."""

    change_model: Callable | None = None     # applied to the model after it is built
    change_params: Callable | None = None    # params -> params
    loss: type | None = None                 # the loss class in place of the family's
    frames: type | None = None               # the training frames in place of ch4_instance.InstanceKittiFrames

    def doc(self) -> str:
        return " ".join(" ".join((f.__doc__ or "").split()) for f in self if f is not None)


ARMS = {"zero_instance_motion": Arm(change_model=zero_instance_motion),
        "longer_training": Arm(change_params=longer_training),
        "no_masking": Arm(change_params=no_masking),
        "no_box_embedding": Arm(change_params=no_box_embedding),
        "thesis_lr": Arm(change_params=thesis_lr),
        "thesis_lr_seed1": Arm(change_params=thesis_lr_under_seed(1)),
        "thesis_lr_seed2": Arm(change_params=thesis_lr_under_seed(2)),
        "thesis_ema": Arm(change_params=thesis_ema),
        "thesis_head_widths": Arm(change_params=thesis_head_widths),
        "segmenter_masks": Arm(change_params=segmenter_masks),
        "input_96x320": Arm(change_params=input_96x320),
        "no_depth_gradient_in_masks": Arm(loss=DepthFrozenInMasks),
        "object_translation_penalty": Arm(loss=ObjectTranslationPenalty),
        "moving_instances_only": Arm(frames=MovingInstanceFrames),
        "own_boxes_in_sources": Arm(change_model=own_box_pooling, loss=OwnBoxLoss)}


def _scores(metrics: dict) -> dict:
    return {part: {m: metrics[part][m] for m in ("abs_rel", "sq_rel")} for part in ("all", "static", "dynamic")}


@contextlib.contextmanager
def _arm_in_place(arm: Arm):
    """ch4_instance builds its models, makes their losses and reads its frames through these module
    attributes (the probes make the loss too), so the arm's changes go there while it runs."""
    build, make_loss, frames = ci.build_model, ci.make_loss, ci.InstanceKittiFrames

    def changed_build(cfg, model_name):
        model = build(cfg, model_name)
        if arm.change_model is not None:
            arm.change_model(model)
        return model

    def changed_loss(model, cfg, segment=None):
        loss = make_loss(model, cfg, segment)
        return arm.loss(loss.objective) if arm.loss is not None else loss

    ci.build_model, ci.make_loss, ci.InstanceKittiFrames = changed_build, changed_loss, arm.frames or frames
    try:
        yield
    finally:
        ci.build_model, ci.make_loss, ci.InstanceKittiFrames = build, make_loss, frames


def _train(params, name: str) -> Path:
    run_dir = RUNS / name
    if not (run_dir / ci.WEIGHTS_NAME).is_file():
        ci.train(params, MODEL, run_dir=run_dir)
    return run_dir


def run(cfg, timeit) -> dict:
    params = load_params("params.yaml")
    rows = {}
    reference = Path("results/ch4/metrics") / f"{MODEL}.json"
    probes = Path("results/ch4/diagnosis") / f"{MODEL}.json"
    if reference.is_file() and probes.is_file():
        rows["study (" + MODEL + ")"] = {"scores": _scores(json.loads(reference.read_text())),
                                         "probes": json.loads(probes.read_text())}
    to_run, kept = selected_arms("DEPTHCAST_DIAGNOSIS_ONLY", ARMS, Path("results/bench/ch4_diagnosis.json"))
    for name, arm in ARMS.items():
        if name not in to_run:
            if name in kept:
                rows[name] = kept[name]
            continue
        arm_params = arm.change_params(params) if arm.change_params else params
        with _arm_in_place(arm):
            start = time.perf_counter()
            run_dir = _train(arm_params, name)
            minutes = (time.perf_counter() - start) / 60   # ~0 when an earlier run is reused
            results = run_dir / "evaluation"
            metrics = evaluate(ci.load_trained(run_dir, arm_params), arm_params, chapter="ch4", name=name,
                               results=results, progress=False)
            model = ci.build_model(arm_params.ch4, MODEL)
            model.load_state_dict(load_file(run_dir / ci.WEIGHTS_NAME))
            probes = instance_diagnosis.diagnose(name, arm_params, results=results, progress=False, model=model)
        rows[name] = {"scores": _scores(metrics), "probes": probes, "doc": arm.doc(), "train_minutes": round(minutes, 2)}
    return {"model": MODEL, "arms": rows}
