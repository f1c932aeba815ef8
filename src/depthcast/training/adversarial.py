"""The training loop for families with several optimisers updated in turn (GANs).

:func:`depthcast.training.fit` steps one optimiser on one loss. An adversarial family instead
alternates: a generator update, then a discriminator update, each on its own loss, with its own
optimiser. :func:`fit_alternating` is the same loop for that case — same sampler (resumable,
order fixed by seed and epoch), same checkpoint file format and resume rules, same dvclive
curves and tqdm bar, same NaN stop, same run-directory layout — and the family supplies::

    step_fn(modules, batch, update) -> logs

which computes its losses and calls ``update(name, loss)`` once per optimiser (in the order it
wants: ``update`` zero-grads, back-propagates, averages gradients over ranks and steps the
optimiser ``name``). ``logs`` are extra scalars for the curves. Any state the family needs to
resume exactly (e.g. an image pool) must be buffers of ``modules``, so it is checkpointed
with the weights.

Under ``torchrun`` each update all-reduces the gradients of its optimiser's parameters (no DDP
wrapper: which parameters take part changes from update to update), so every rank applies the
same step; ``cfg.batch_size`` is the global batch.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import Dataset

from depthcast.config import RuntimeConfig, TrainConfig
from depthcast.runtime import set_deterministic

from . import checkpoint as ck
from . import distributed as dd
from .curves import Curves
from .loop import (NonFiniteLossError, _derived_seed, _make_loader, _mean_logs, _resume, finished_run, save_state,
                   start_run_dir, to_device, write_final)

Update = Callable[[str, torch.Tensor], float]
StepFn = Callable[[nn.Module, Any, Update], Mapping[str, float | torch.Tensor]]


class _Group:
    """Several optimisers (or schedulers) behind one ``state_dict``/``load_state_dict``, so that
    the checkpoint and resume code of :mod:`depthcast.training.loop` serves them unchanged."""

    def __init__(self, members: Mapping[str, Any]):
        self.members = dict(members)

    def state_dict(self) -> dict[str, Any]:
        return {name: m.state_dict() for name, m in self.members.items()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if set(state) != set(self.members):
            raise ValueError(f"checkpoint holds {sorted(state)}, this run has {sorted(self.members)}")
        for name, m in self.members.items():
            m.load_state_dict(state[name])

    def step(self) -> None:
        for m in self.members.values():
            m.step()


class _Updater:
    """``update(name, loss)``: one optimiser step on ``loss``, stopped before it if not finite."""

    def __init__(self, optimizers: Mapping[str, torch.optim.Optimizer], info: dd.DistInfo):
        self.optimizers, self.info = optimizers, info
        self.step = 0  # the step being computed (1-based), for error messages
        self.last_checkpoint = "none written yet"
        self.values: dict[str, float] = {}

    def __call__(self, name: str, loss: torch.Tensor) -> float:
        if name not in self.optimizers:
            raise KeyError(f"no optimiser named {name!r}; have {', '.join(self.optimizers)}")
        if loss.ndim != 0:
            raise ValueError(f"update({name!r}): loss must be a scalar, got shape {tuple(loss.shape)}")
        value = dd.all_reduce_mean(loss.detach().float()).item()
        if not math.isfinite(value):
            raise NonFiniteLossError(self.step, value, self.last_checkpoint)
        opt = self.optimizers[name]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.info.distributed:
            world = dist.get_world_size()
            for group in opt.param_groups:
                for p in group["params"]:
                    if p.grad is not None:
                        dist.all_reduce(p.grad, op=dist.ReduceOp.SUM)
                        p.grad /= world
        opt.step()
        self.values[name] = value
        return value


def linear_decay(steps: int, decay_from: float) -> Callable[[int], float]:
    """lr factor for ``LambdaLR``: 1 until ``decay_from · steps``, then linearly to 0 at ``steps``
    (the pix2pix / CycleGAN schedule)."""
    start = decay_from * steps

    def factor(step: int) -> float:
        if step < start or steps <= start:
            return 1.0
        return max(0.0, 1.0 - (step - start) / (steps - start))

    return factor


def fit_alternating(
    modules: nn.Module,
    optimizers: Mapping[str, torch.optim.Optimizer],
    step_fn: StepFn,
    dataset: Dataset,
    cfg: TrainConfig,
    run_dir: str | Path,
    *,
    seed: int,
    runtime: RuntimeConfig,
    schedulers: Mapping[str, Any] | None = None,
    collate_fn: Callable[[list], Any] | None = None,
    on_step_end: Callable[[int, float], None] | None = None,
) -> dict[str, Any]:
    """Train ``modules`` for ``cfg.max_steps`` steps of ``step_fn``; resume from ``run_dir`` if possible.

    ``optimizers`` (name → optimiser over parameters of ``modules``) are built by the caller
    after ``modules`` is on its device (:func:`depthcast.training.choose_device`);
    ``schedulers`` (name → scheduler) are stepped once per step. The logged ``train/loss`` is the
    sum of the step's update losses; each also appears as ``train/<name>_loss``. Returns the final
    metrics (as written to ``train_metrics.json``) plus ``resumed_from_step``.
    """
    info = dd.setup(runtime.device)
    prev_det = (torch.are_deterministic_algorithms_enabled(),
                torch.is_deterministic_algorithms_warn_only_enabled())
    try:
        return _fit(info, modules, dict(optimizers), step_fn, dataset, cfg, runtime, Path(run_dir), seed,
                    dict(schedulers or {}), collate_fn, on_step_end)
    finally:
        torch.use_deterministic_algorithms(prev_det[0], warn_only=prev_det[1])
        dd.teardown(info)


def _fit(info: dd.DistInfo, modules: nn.Module, optimizers: dict, step_fn: StepFn, dataset, cfg: TrainConfig,
         runtime: RuntimeConfig, run_dir: Path, seed: int, schedulers: dict, collate_fn, on_step_end) -> dict[str, Any]:
    if not optimizers:
        raise ValueError("fit_alternating needs at least one optimiser")
    local_batch = dd.local_batch_size(cfg.batch_size, info.world_size)
    set_deterministic(runtime.deterministic)
    modules.to(info.device)
    opt_group = _Group(optimizers)
    sched_group = _Group(schedulers) if schedulers else None

    ckpt_path = run_dir / ck.CHECKPOINT_NAME
    # seeds every RNG for a fresh run (the caller built the modules from its own seed before)
    ck.seed_everything(seed + info.rank)
    done = finished_run(info, run_dir, modules, cfg, seed)
    if done is not None:
        return done
    step, epoch, batch_in_epoch, last_loss = _resume(info, ckpt_path, modules, opt_group, sched_group, cfg, seed)
    start_step = step
    modules.train()
    loader, sampler, generator = _make_loader(dataset, info, cfg, runtime.num_workers, seed, local_batch, collate_fn)
    batches_per_epoch = len(loader)
    update = _Updater(optimizers, info)
    if step:
        update.last_checkpoint = f"{ckpt_path} (step {step})"

    start_run_dir(info, run_dir, step, cfg)

    def save() -> None:
        save_state(info, ckpt_path, step=step, epoch=epoch, batch_in_epoch=batch_in_epoch, model=modules,
                   optimizer=opt_group, scheduler=sched_group, loss=last_loss, seed=seed, cfg=cfg)

    curves = Curves(run_dir / "dvclive", enabled=info.is_main, total=cfg.max_steps, start_step=step,
                    resume=start_step > 0)
    window_start, window_steps = time.perf_counter(), 0
    try:
        while step < cfg.max_steps:
            sampler.set_epoch(epoch)
            if hasattr(dataset, "set_epoch"):  # as fit(): augmentation seeded per (seed, epoch, index)
                dataset.set_epoch(epoch)
            sampler.start = batch_in_epoch * local_batch
            generator.manual_seed(_derived_seed(seed, info.rank, epoch))
            for batch in loader:
                update.step, update.values = step + 1, {}
                logs = step_fn(modules, to_device(batch, info.device), update)
                if not update.values:
                    raise RuntimeError("step_fn made no update(name, loss) call")
                if sched_group is not None:
                    sched_group.step()
                value = sum(update.values.values())
                step, batch_in_epoch, last_loss = step + 1, batch_in_epoch + 1, value
                if batch_in_epoch == batches_per_epoch:
                    epoch, batch_in_epoch = epoch + 1, 0
                window_steps += 1
                if step % cfg.log_every == 0 or step == cfg.max_steps:
                    extra = _mean_logs(logs or {}, info.device)
                    now = time.perf_counter()
                    rate = window_steps * cfg.batch_size / max(now - window_start, 1e-9)
                    lrs = {f"train/lr_{n}": float(o.param_groups[0]["lr"]) for n, o in optimizers.items()}
                    losses = {f"train/{n}_loss": v for n, v in update.values.items()}
                    curves.log(step, {"train/loss": value, **losses, **lrs,
                                      **{f"train/{k}": v for k, v in extra.items()}})
                    curves.show(value, rate)   # the rate to the bar only (Curves.show)
                    window_start, window_steps = now, 0
                curves.advance()
                if step % cfg.checkpoint_every == 0 or step == cfg.max_steps:
                    save()
                    update.last_checkpoint = f"{ckpt_path} (step {step})"
                if on_step_end is not None:
                    on_step_end(step, value)
                if step >= cfg.max_steps:
                    break

        metrics = write_final(info, run_dir, modules, step=step, loss=last_loss, seed=seed, cfg=cfg)
    finally:
        curves.close()
    dd.barrier()
    return {**metrics, "resumed_from_step": start_step}
