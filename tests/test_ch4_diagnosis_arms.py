"""The instruments of chapter 4's diagnosis trainings (``benchmarks/ch4_diagnosis.py``): each arm
changes exactly what it says, checked on small tensors with known answers."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from depthcast.bench import load_module
from depthcast.data.sequences import CH4
from depthcast.depthkit.common import Objective
from depthcast.depthkit.instances import Instances
from depthcast.models.instance_depth import InstanceDepthOutput

ROOT = Path(__file__).resolve().parents[1]
B, N, S, H, W = 2, 1, 2, 8, 12


@pytest.fixture(scope="module")
def diagnosis():
    return load_module(ROOT / "benchmarks" / "ch4_diagnosis.py")


def _instances() -> Instances:
    masks = torch.zeros(B, N, H, W, dtype=torch.bool)
    masks[:, 0, 2:5, 3:7] = True                               # one object, the same in both images
    source_masks = torch.zeros(B, S, N, H, W, dtype=torch.bool)
    source_masks[:, 0, 0, 2:5, 4:8] = True                     # one pixel to the right in the first source
    source_masks[:, 1, 0, 3:6, 3:7] = True                     # one pixel down in the second
    boxes = torch.tensor([3.0, 2.0, 7.0, 5.0]).expand(B, N, 4).clone()
    valid = torch.ones(B, N, dtype=torch.bool)
    return Instances(masks, boxes, valid, source_masks, source_masks.flatten(-2).any(-1), torch.full((B, N), 1000))


class _FixedOutput(nn.Module):
    """A model whose depth maps are its parameters (two scales) and whose poses are fixed."""

    def __init__(self, instance_translation: float = 2.0, ego_translation: float = 1.0):
        super().__init__()
        self.maps = nn.ParameterList([nn.Parameter(torch.full((B, 1, H, W), 0.5)),
                                      nn.Parameter(torch.full((B, 1, H // 2, W // 2), 0.5))])
        self.t_inst, self.t_ego = instance_translation, ego_translation

    def forward(self, target, sources, boxes, valid):
        ego = torch.eye(4).expand(B, S, 4, 4).clone()
        ego[..., 2, 3] = self.t_ego
        inst = torch.eye(4).expand(B, N, S, 4, 4).clone()
        inst[..., 2, 3] = self.t_inst
        return InstanceDepthOutput(disps=list(self.maps), depths=list(self.maps), ego_poses=ego, instance_poses=inst,
                                   valid=valid, ego_vectors=torch.zeros(B, S, 6), instance_vectors=None)


def _loss(cls, instance_warmup: int = 0):
    return cls(Objective(CH4, instance_warmup=instance_warmup))


def _forward(loss, model, inst):
    images = torch.rand(B, 3, 3, H, W)
    return loss.forward(model, images, torch.eye(3).expand(B, 3, 3), 1, [0, 2], (True, False), inst)


def test_no_depth_gradient_inside_the_instance_masks_only_once_the_instance_poses_warp(diagnosis):
    inst, model = _instances(), _FixedOutput()
    loss = _loss(diagnosis.DepthFrozenInMasks, instance_warmup=5)
    loss.at_step(5)
    out = _forward(loss, model, inst)
    sum(d.sum() for d in out.disps).backward()
    full, half = model.maps[0].grad, model.maps[1].grad
    inside = inst.masks.any(1, keepdim=True)
    assert (full[inside] == 0).all() and (full[~inside] == 1).all()
    half_inside = torch.zeros_like(half, dtype=torch.bool)
    half_inside[:, :, 1:3, 2:4] = True   # rows 2, 4 and columns 4, 6 of the full mask (nearest)
    assert (half[half_inside] == 0).all() and (half[~half_inside] == 1).all()
    assert torch.equal(out.disps[0].detach(), model.maps[0].detach())        # the values themselves unchanged

    model.zero_grad()
    loss.at_step(4)   # still rigid: the depth keeps its gradient everywhere
    sum(d.sum() for d in _forward(loss, model, inst).disps).backward()
    assert (model.maps[0].grad == 1).all()


def test_own_box_pooling_hands_each_frame_its_own_box_in_the_heads_frame_major_order(diagnosis):
    seen = []

    def roi(feats, boxes, sizes):
        seen.append([b.clone() for b in boxes])
        return torch.zeros(len(boxes))

    inst = _instances()
    pooling = diagnosis.OwnBoxPooling(roi)
    target_boxes = [inst.boxes[b] for _ in range(S + 1) for b in range(B)]
    pooling({}, target_boxes, None)                        # nothing set yet: the boxes it is given
    own = diagnosis.instance_head_probe.own_boxes(inst)    # (B, s+1, N, 4)
    pooling.frame_boxes = own
    pooling({}, target_boxes, None)
    assert all(torch.equal(a, b) for a, b in zip(seen[0], target_boxes))
    assert torch.equal(own[:, 0], inst.boxes)                                # the target: its own box
    assert torch.equal(own[0, 1, 0], torch.tensor([4.0, 2.0, 8.0, 5.0]))   # first source: one pixel right
    assert torch.equal(own[0, 2, 0], torch.tensor([3.0, 3.0, 7.0, 6.0]))   # second source: one pixel down
    assert all(torch.equal(seen[1][f * B + b], own[b, f]) for f in range(S + 1) for b in range(B))


def test_the_translation_penalty_adds_its_weight_times_the_object_to_ego_ratio(diagnosis, monkeypatch):
    inst, model = _instances(), _FixedOutput(instance_translation=3.0, ego_translation=1.5)
    loss = _loss(diagnosis.ObjectTranslationPenalty, instance_warmup=2)

    def photometric_only(self, model, batch):   # the family's loss, reduced to its forward pass and zero
        self.forward(model, batch["image"], batch["K"], 1, [0, 2], (True, False), inst)
        return torch.zeros(()), {}

    monkeypatch.setattr(diagnosis.InstanceDepthLoss, "loss", photometric_only)
    batch = {"image": torch.rand(B, 3, 3, H, W), "K": torch.eye(3).expand(B, 3, 3)}
    loss.at_step(2)
    total, logs = loss.loss(model, batch)
    assert total.item() == pytest.approx(loss.WEIGHT * 3.0 / 1.5)
    assert logs["object_to_ego_penalty"].item() == pytest.approx(2.0)
    loss.at_step(1)   # before the instance poses warp: no penalty
    assert loss.loss(model, batch)[0].item() == 0.0
