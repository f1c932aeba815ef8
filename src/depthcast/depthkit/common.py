"""What every family's loss shares: the bf16 switch, the snippet layout, warm-up schedules, the registry.

A family's loss is a :class:`FamilyLoss`: ``loss(model, batch) -> (loss, logs)``, the callable
:func:`~depthcast.training.fit` takes (``model`` may be the DDP wrapper, so the loss calls
``model(...)``), with ``at_step`` for fit's ``on_step_start``. Losses register for their model
class (:func:`register_loss`); :func:`family_loss` finds the one of a model.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from depthcast.data.sequences import SnippetSpec
from depthcast.losses.reprojection import ObjectiveOptions

Batch = Mapping[str, Any]


def autocast(precision: str, device: torch.device):
    """bf16 autocast for the networks (``precision == "bf16"``), else nothing; losses and geometry
    run in fp32 (the families cast the network outputs)."""
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def unwrap(model: nn.Module) -> nn.Module:
    """The module inside a DDP wrapper (or the model itself)."""
    return model.module if hasattr(model, "module") else model


@dataclass(frozen=True)
class Objective:
    """How a family is trained: the snippet layout, the objective's switches and the schedules.

    ``automask_warmup``: the first steps train without the auto-mask (from near-identity initial
    poses the mask keeps only the pixels that the current random motion explains, and on the
    synthetic street the pose network then never finds the ego motion; experiments/ch4).
    ``instance_warmup``: the first steps warp rigidly (piece-wise rigid families only).
    ``instances``: ``(batch, target_position, source_positions) -> Instances`` for the families
    that need instance masks (:class:`depthcast.depthkit.instances.BatchInstances`).
    """

    spec: SnippetSpec
    options: ObjectiveOptions = ObjectiveOptions()
    precision: str = "fp32"
    automask_warmup: int = 0
    instance_warmup: int = 0
    instances: Callable[..., Any] | None = None

    def single_target(self) -> tuple[int, int, list[int], tuple[bool, ...]]:
        """``(target offset, its position, source positions, source_is_earlier)`` of a one-target spec."""
        if len(self.spec.targets) != 1:
            raise ValueError(f"snippet {self.spec.name!r} has targets {self.spec.targets}; this family's loss "
                             "takes one (use losses.reprojection.multi_target_loss for several)")
        (target,) = self.spec.targets
        sources = self.spec.sources[target]
        return target, self.spec.position(target), [self.spec.position(o) for o in sources], \
            tuple(o < target for o in sources)


class FamilyLoss:
    """Base of a family's loss: knows the objective and the steps done (``at_step``)."""

    family: ClassVar[type | None] = None     # the model class it is registered for
    uses_instances: ClassVar[bool] = False   # reads Objective.instances (instance masks of the batch)

    def __init__(self, objective: Objective):
        self.objective = objective
        self.step = 0
        self._warmup_options = dataclasses.replace(objective.options, automask=False)

    def at_step(self, step: int) -> None:
        """fit's ``on_step_start``: the optimiser steps done before this one (resumes included)."""
        self.step = int(step)

    def options(self) -> ObjectiveOptions:
        """The objective's switches at the current step (no auto-mask during its warm-up)."""
        return self._warmup_options if self.step < self.objective.automask_warmup else self.objective.options

    def __call__(self, model: nn.Module, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        return self.loss(model, batch)

    def loss(self, model: nn.Module, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        raise NotImplementedError


_LOSSES: dict[type, type[FamilyLoss]] = {}


def register_loss(model_class: type[nn.Module]) -> Callable[[type[FamilyLoss]], type[FamilyLoss]]:
    """Class decorator: the decorated :class:`FamilyLoss` is the loss of ``model_class`` (and subclasses)."""
    def register(loss_class: type[FamilyLoss]) -> type[FamilyLoss]:
        _LOSSES[model_class] = loss_class
        loss_class.family = model_class
        return loss_class
    return register


def family_loss(model: nn.Module, objective: Objective) -> FamilyLoss:
    """The registered loss of ``model``'s family, for ``objective`` (import the family's depthkit
    module first: its import registers it)."""
    for cls in type(unwrap(model)).__mro__:
        if cls in _LOSSES:
            return _LOSSES[cls](objective)
    known = ", ".join(sorted(c.__name__ for c in _LOSSES)) or "none imported"
    raise TypeError(f"no loss registered for {type(unwrap(model)).__name__} (registered: {known})")

