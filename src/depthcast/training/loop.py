"""The one shared training loop: it iterates, steps, checkpoints and logs — nothing model-specific.

A model family supplies ``loss_fn(model, batch) -> (loss, logs)``; ``loss`` is a scalar tensor
averaged over the (local) batch, ``logs`` a mapping of extra scalars with the same keys on every
rank. ``loss_fn`` must call ``model(...)`` (the DDP wrapper's forward), not ``model.module``.

Run-directory layout (written by rank 0 only)::

    checkpoint.pt          latest checkpoint, replaced atomically; loads with weights_only=True;
                           removed when the run finishes (module doc: a finished run)
    dvclive/               curves for ``dvc plots`` (plots/metrics/train/*.tsv)
    model.safetensors      final weights (the EMA's, with ``ema_decay``)  } written last, so their
    raw_model.safetensors  with ``ema_decay``: the optimised weights      } presence means the
    train_metrics.json     final loss, steps, weights digests             } run finished

Weight EMA (``fit(ema_decay=d)``): after every optimiser step ``W_ema <- d W_ema + (1 - d) W``
(the first step copies; buffers averaged too: ``torch.optim.swa_utils.AveragedModel`` with
``get_ema_multi_avg_fn``). Its state is part of the checkpoint, so a resumed run averages exactly
as an uninterrupted one. Validation scores the optimised weights.

Resuming: the same command on the same ``run_dir`` continues from ``checkpoint.pt``. Sample order
depends only on (seed, epoch) and every RNG state is restored, so a resumed run ends with the same
weights and metrics as an uninterrupted one (same seed, same machine, same number of processes).

A finished run keeps its weights, curves and metrics but not its resume state: the checkpoint holds
the weights four times over (Adam's two moments, the average), ~390 MB for a chapter-4 model, and
nothing reads it once the final weights exist. The same command on a finished ``run_dir`` loads the
final weights into the model and returns the recorded metrics (:func:`finished_run`); a different
seed, batch, step count or EMA decay is refused, as a resume would be.
"""

from __future__ import annotations

import itertools
import json
import math
import random
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from depthcast.config import ConfigError, RuntimeConfig, TrainConfig
from depthcast.errors import UserError
from depthcast.io import atomic_write, atomic_write_json, remove_stale_temporaries
from depthcast.runtime import set_deterministic

from . import checkpoint as ck
from . import distributed as dd
from .curves import Curves

LossFn = Callable[[nn.Module, Any], "tuple[torch.Tensor, Mapping[str, float | torch.Tensor]]"]
OptimizerFactory = Callable[[nn.Module], torch.optim.Optimizer]
SchedulerFactory = Callable[[torch.optim.Optimizer], Any]

WEIGHTS_NAME = "model.safetensors"
RAW_WEIGHTS_NAME = "raw_model.safetensors"   # written beside the EMA weights when fit averages
METRICS_NAME = "train_metrics.json"


class NonFiniteLossError(UserError, FloatingPointError):
    """The loss became NaN or infinite; raised on every rank before the bad step is applied."""

    def __init__(self, step: int, loss: float, last_checkpoint: str):
        self.step, self.loss = step, loss
        super().__init__(f"step {step}: loss is {loss} (not finite); training stopped before applying "
                         f"this step. Last good checkpoint, untouched: {last_checkpoint}")


class _ResumableSampler(DistributedSampler):
    """``DistributedSampler`` that can start part-way through an epoch (mid-epoch resume).

    The order within an epoch is fixed by (seed, epoch); skipping the first ``start`` indices of
    this rank's share drops exactly the batches consumed before the checkpoint.
    """

    start = 0
    keyed = False  # yield (sample_seed, index) keys for _SeededSamples instead of bare indices

    def __iter__(self):
        it = itertools.islice(super().__iter__(), self.start, None)
        if not self.keyed:
            return it
        return ((_derived_seed(self.seed, self.epoch, i), i) for i in it)

    def __len__(self) -> int:
        return super().__len__() - self.start


class _SeededSamples(Dataset):
    """Loader-worker view of a dataset: reseeds torch/NumPy/``random`` before each sample.

    A worker's RNG stream depends on which batches it was handed, and a mid-epoch resume hands out
    batches differently. Seeding from (seed, epoch, index) makes a sample's random augmentation
    independent of that, so resume stays exact with ``num_workers > 0``. (With ``num_workers=0``
    samples draw from the main process's RNG, which the checkpoint restores.)
    """

    def __init__(self, dataset: Dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: tuple[int, int]):
        sample_seed, index = key
        ck.seed_everything(sample_seed)
        return self.dataset[index]


def _seed_worker(worker_id: int) -> None:
    # torch seeds each worker from the loader's generator; give random/NumPy the same seed.
    s = torch.initial_seed() % 2**32
    random.seed(s)
    np.random.seed(s)


def _derived_seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1, dtype=np.uint64)[0] >> 1)


def to_device(batch: Any, device: torch.device) -> Any:
    """Move every tensor in a (nested) batch of dicts/lists/tuples to ``device``."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, Mapping):
        return {k: to_device(v, device) for k, v in batch.items()}
    if isinstance(batch, (list, tuple)):
        return type(batch)(to_device(v, device) for v in batch)
    return batch


def _default_optimizer(cfg: TrainConfig) -> OptimizerFactory:
    return lambda model: torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def fit(
    model: nn.Module,
    loss_fn: LossFn,
    dataset: Dataset,
    cfg: TrainConfig,
    run_dir: str | Path,
    *,
    seed: int,
    runtime: RuntimeConfig,
    optimizer_factory: OptimizerFactory | None = None,
    scheduler_factory: SchedulerFactory | None = None,
    collate_fn: Callable[[list], Any] | None = None,
    on_step_end: Callable[[int, float], None] | None = None,
    on_step_start: Callable[[int], None] | None = None,
    validate: Callable[[nn.Module], Mapping[str, float]] | None = None,
    validate_every: int = 0,
    ema_decay: float = 0.0,
) -> dict[str, Any]:
    """Train ``model`` in place for ``cfg.max_steps`` optimiser steps; resume from ``run_dir`` if possible.

    ``optimizer_factory(model)`` defaults to Adam(lr, weight_decay); ``scheduler_factory(optimizer)``
    is stepped once per step. ``on_step_start(steps_done)`` runs on every rank before each step
    (after a resume, first with the checkpoint's step), for schedules inside ``loss_fn``;
    ``on_step_end(step, loss)`` runs on every rank after each step (and after that step's
    checkpoint). ``validate(model)`` runs every ``validate_every`` steps and at the last one, in
    eval mode without gradients; its scalars join the curves as ``val/<name>``.
    ``ema_decay`` in (0, 1): keep an exponential moving average of the weights (module doc), written
    as ``model.safetensors`` with the raw weights as ``raw_model.safetensors``; 0 = off.
    ``runtime`` (``params.runtime``) gives the device, the loader's workers and determinism.
    A dataset with ``set_epoch(epoch)`` is told each epoch before its batches are drawn. Works as
    a lone process or under ``torchrun`` (DDP), where
    ``cfg.batch_size`` is the global batch. Returns the final metrics (as written to
    ``train_metrics.json``) plus ``resumed_from_step`` (0 for a fresh run).
    """
    info = dd.setup(runtime.device)
    prev_det = (torch.are_deterministic_algorithms_enabled(),
                torch.is_deterministic_algorithms_warn_only_enabled())
    try:
        return _fit(info, model, loss_fn, dataset, cfg, runtime, Path(run_dir), seed, optimizer_factory,
                    scheduler_factory, collate_fn, on_step_end, validate, validate_every, on_step_start,
                    ema_decay)
    finally:
        torch.use_deterministic_algorithms(prev_det[0], warn_only=prev_det[1])
        dd.teardown(info)


def _fit(info: dd.DistInfo, model, loss_fn, dataset, cfg: TrainConfig, runtime: RuntimeConfig, run_dir: Path,
         seed: int, optimizer_factory, scheduler_factory, collate_fn, on_step_end, validate=None,
         validate_every: int = 0, on_step_start=None, ema_decay: float = 0.0) -> dict[str, Any]:
    local_batch = dd.local_batch_size(cfg.batch_size, info.world_size)
    set_deterministic(runtime.deterministic)
    ck.seed_everything(seed + info.rank)  # ranks differ (dropout), the sampler's seed does not

    if not 0.0 <= ema_decay < 1.0:
        raise ValueError(f"ema_decay must be in [0, 1), got {ema_decay}")
    model.to(info.device)
    optimizer = (optimizer_factory or _default_optimizer(cfg))(model)
    scheduler = scheduler_factory(optimizer) if scheduler_factory else None
    ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(ema_decay), use_buffers=True) if ema_decay else None

    ckpt_path = run_dir / ck.CHECKPOINT_NAME
    done = finished_run(info, run_dir, model, cfg, seed, ema_decay)
    if done is not None:
        return done
    step, epoch, batch_in_epoch, last_loss = _resume(info, ckpt_path, model, optimizer, scheduler, cfg, seed,
                                                     ema, ema_decay)
    start_step, last_ckpt_step = step, step

    net: nn.Module = model
    if info.distributed:
        net = DistributedDataParallel(model, device_ids=[info.device.index] if info.device.type == "cuda" else None)
    model.train()
    loader, sampler, generator = _make_loader(dataset, info, cfg, runtime.num_workers, seed, local_batch, collate_fn)
    batches_per_epoch = len(loader)

    start_run_dir(info, run_dir, step, cfg)

    def save() -> None:
        save_state(info, ckpt_path, step=step, epoch=epoch, batch_in_epoch=batch_in_epoch, model=model,
                   optimizer=optimizer, scheduler=scheduler, loss=last_loss, seed=seed, cfg=cfg, ema=ema,
                   ema_decay=ema_decay)

    curves = Curves(run_dir / "dvclive", enabled=info.is_main, total=cfg.max_steps, start_step=step,
                    resume=start_step > 0)
    window_start, window_steps = time.perf_counter(), 0
    try:
        while step < cfg.max_steps:
            sampler.set_epoch(epoch)
            if hasattr(dataset, "set_epoch"):  # e.g. augmentation draws seeded per (seed, epoch, index)
                dataset.set_epoch(epoch)
            sampler.start = batch_in_epoch * local_batch
            generator.manual_seed(_derived_seed(seed, info.rank, epoch))  # worker seeds: f(seed, epoch)
            for batch in loader:
                if on_step_start is not None:
                    on_step_start(step)
                loss, logs = loss_fn(net, to_device(batch, info.device))
                if loss.ndim != 0:
                    raise ValueError(f"loss_fn must return a scalar loss, got shape {tuple(loss.shape)}")
                # Checked before backward, on the mean over ranks, so all ranks stop together.
                value = dd.all_reduce_mean(loss.detach().float()).item()
                if not math.isfinite(value):
                    raise NonFiniteLossError(step + 1, value, f"{ckpt_path} (step {last_ckpt_step})"
                                             if last_ckpt_step else "none written yet")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                if scheduler is not None:
                    scheduler.step()
                if ema is not None:
                    ema.update_parameters(model)
                step, batch_in_epoch, last_loss = step + 1, batch_in_epoch + 1, value
                if batch_in_epoch == batches_per_epoch:
                    epoch, batch_in_epoch = epoch + 1, 0
                window_steps += 1

                if step % cfg.log_every == 0 or step == cfg.max_steps:
                    extra = _mean_logs(logs, info.device)
                    now = time.perf_counter()
                    rate = window_steps * cfg.batch_size / max(now - window_start, 1e-9)
                    curves.log(step, {"train/loss": value, "train/lr": float(optimizer.param_groups[0]["lr"]),
                                      **{f"train/{k}": v for k, v in extra.items()}})
                    curves.show(value, rate)   # the rate to the bar only (Curves.show)
                    window_start, window_steps = now, 0
                curves.advance()
                if step % cfg.checkpoint_every == 0 or step == cfg.max_steps:
                    save()
                    last_ckpt_step = step
                if validate is not None and (step == cfg.max_steps or (validate_every and step % validate_every == 0)):
                    model.eval()
                    with torch.no_grad():
                        scores = validate(model)
                    model.train()
                    curves.log(step, {f"val/{k}": float(v) for k, v in scores.items()})
                if on_step_end is not None:
                    on_step_end(step, value)
                if step >= cfg.max_steps:
                    break

        metrics = write_final(info, run_dir, model, step=step, loss=last_loss, seed=seed, cfg=cfg,
                              ema=ema, ema_decay=ema_decay)
    finally:
        curves.close()
    dd.barrier()  # when fit returns on any rank, rank 0's files are complete
    return {**metrics, "resumed_from_step": start_step}


# ---- pieces shared with training/adversarial.py (the multi-optimiser loop) ----------------------

def start_run_dir(info: dd.DistInfo, run_dir: Path, step: int, cfg: TrainConfig) -> None:
    """Rank 0 prepares ``run_dir``; nothing may look finished while training runs."""
    if info.is_main and step < cfg.max_steps:
        run_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(run_dir)
        for name in (METRICS_NAME, WEIGHTS_NAME, RAW_WEIGHTS_NAME):
            (run_dir / name).unlink(missing_ok=True)


def save_state(info: dd.DistInfo, path: Path, *, step: int, epoch: int, batch_in_epoch: int, model, optimizer,
               scheduler, loss: float, seed: int, cfg: TrainConfig, ema: AveragedModel | None = None,
               ema_decay: float = 0.0) -> None:
    """Write the checkpoint (collective: every rank calls it, rank 0 writes)."""
    rngs = dd.all_gather_object(ck.capture_rng())
    if info.is_main:
        ck.save_checkpoint(path, {
            "format": ck.FORMAT_VERSION, "step": step, "epoch": epoch, "batch_in_epoch": batch_in_epoch,
            "model": model.state_dict(), "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict() if scheduler is not None else None,
            "rng": rngs, "loss": loss, "seed": seed, "world_size": info.world_size,
            "global_batch_size": cfg.batch_size,
            "ema_decay": float(ema_decay), "ema": ema.state_dict() if ema is not None else None,
        })


def _cpu_state(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous().clone() for k, v in module.state_dict().items()}


def write_final(info: dd.DistInfo, run_dir: Path, model: nn.Module, *, step: int, loss: float, seed: int,
                cfg: TrainConfig, ema: AveragedModel | None = None, ema_decay: float = 0.0) -> dict[str, Any]:
    """The final weights and ``train_metrics.json`` (rank 0), written last; returns the metrics.

    ``weights_sha256`` digests the optimised weights; with an EMA, ``model.safetensors`` holds the
    averaged ones (``ema_weights_sha256``) and ``raw_model.safetensors`` the optimised ones, both
    written (atomically) before ``train_metrics.json``.
    """
    final = _cpu_state(model)
    metrics = {"steps": step, "final_loss": loss, "weights_sha256": ck.state_dict_sha256(final),
               "world_size": info.world_size, "global_batch_size": cfg.batch_size, "seed": seed}
    averaged = _cpu_state(ema.module) if ema is not None else None
    if averaged is not None:
        metrics.update(ema_decay=float(ema_decay), ema_weights_sha256=ck.state_dict_sha256(averaged))
    if info.is_main:
        from safetensors.torch import save as st_save

        # one metadata key only: safetensors writes several in a per-process random order (not byte-stable)
        meta = {"step": str(step)}
        if averaged is not None:
            atomic_write(run_dir / RAW_WEIGHTS_NAME, lambda f: f.write(st_save(final, metadata=meta)))
            atomic_write(run_dir / WEIGHTS_NAME, lambda f: f.write(st_save(averaged, metadata=meta)))
        else:
            atomic_write(run_dir / WEIGHTS_NAME, lambda f: f.write(st_save(final, metadata=meta)))
        atomic_write_json(run_dir / METRICS_NAME, metrics, sort_keys=True)
        (run_dir / ck.CHECKPOINT_NAME).unlink(missing_ok=True)   # after the metrics: a kill in between resumes
    return metrics


def finished_run(info: dd.DistInfo, run_dir: Path, model: nn.Module, cfg: TrainConfig, seed: int,
                 ema_decay: float = 0.0) -> dict[str, Any] | None:
    """A ``run_dir`` that finished (metrics and weights, no checkpoint left) under this configuration:
    its optimised weights loaded into ``model``, its metrics returned; None for any other folder.

    Rank 0 reads the folder and hands it to the others, as :func:`_resume` does; every rank then
    checks it, so a refusal stops all of them (none waits for a rank that raised)."""
    found: tuple | None = None
    metrics_path, weights_path = run_dir / METRICS_NAME, run_dir / (RAW_WEIGHTS_NAME if ema_decay else WEIGHTS_NAME)
    if info.is_main and metrics_path.is_file() and weights_path.is_file() \
            and not (run_dir / ck.CHECKPOINT_NAME).exists():
        from safetensors.torch import load_file

        path = metrics_path
        try:   # a truncated or foreign file is named
            metrics = json.loads(metrics_path.read_text())
            path = weights_path
            found = (metrics, load_file(weights_path), None)
        except Exception as err:
            found = (None, None, f"{path}: unreadable, in a finished run ({type(err).__name__}: {err})")
    found = dd.broadcast_object(found)
    if found is None:
        return None
    metrics, weights, error = found
    if error is not None:
        raise ck.CheckpointError(error)
    for key, now, then in (("seed", seed, metrics.get("seed")),
                           ("batch_size", cfg.batch_size, metrics.get("global_batch_size")),
                           ("max_steps", cfg.max_steps, metrics.get("steps")),
                           ("ema_decay", float(ema_decay), float(metrics.get("ema_decay", 0.0)))):
        if now != then:
            raise ConfigError(f"{key}: {now} differs from {then} in {metrics_path}, a finished run that "
                              f"keeps no resume state; use a fresh run directory")
    model.load_state_dict(weights)
    if info.is_main:
        print(f"{run_dir} finished at step {metrics['steps']}: its weights are loaded, nothing is trained",
              file=sys.stderr, flush=True)
    return {**metrics, "resumed_from_step": metrics["steps"]}


def _mean_logs(logs: Mapping[str, Any], device: torch.device) -> dict[str, float]:
    """Average the family's extra scalars over ranks (one collective, keys in sorted order)."""
    if not logs:
        return {}
    keys = sorted(logs)
    vals = torch.stack([torch.as_tensor(logs[k], dtype=torch.float64).detach().reshape(()).cpu() for k in keys])
    vals = dd.all_reduce_mean(vals.to(device))
    return dict(zip(keys, vals.tolist()))


def _resume(info: dd.DistInfo, ckpt_path: Path, model: nn.Module, optimizer, scheduler, cfg: TrainConfig,
            seed: int, ema: AveragedModel | None = None, ema_decay: float = 0.0) -> tuple[int, int, int, float]:
    """Load ``ckpt_path`` if it exists; return (step, epoch, batch_in_epoch, last loss).

    Rank 0 reads the checkpoint and hands it to the others, so no shared disk is needed.
    """
    state = ck.load_checkpoint(ckpt_path) if info.is_main and ckpt_path.exists() else None
    state = dd.broadcast_object(state)
    if state is None:
        return 0, 0, 0, float("nan")
    if state["step"] > cfg.max_steps:
        raise ConfigError(f"max_steps: {cfg.max_steps} is below the step of {ckpt_path} "
                          f"({state['step']}); use a fresh run directory")
    # The sample order and the position within an epoch only replay under the same seed and batch.
    for key, now, then in (("seed", seed, state.get("seed")),
                           ("batch_size", cfg.batch_size, state.get("global_batch_size"))):
        if then is not None and now != then:
            raise ConfigError(f"{key}: {now} differs from {then} in {ckpt_path}; resume with the same "
                              f"value or use a fresh run directory")
    then_decay = float(state.get("ema_decay") or 0.0)
    if then_decay != float(ema_decay):
        raise ConfigError(f"ema_decay: {ema_decay} differs from {then_decay} in {ckpt_path}; resume with the "
                          f"same value or use a fresh run directory")
    model.load_state_dict(state["model"])
    if ema is not None:
        ema.load_state_dict(state["ema"])
    optimizer.load_state_dict(state["optimizer"])
    if scheduler is not None and state.get("scheduler") is not None:
        scheduler.load_state_dict(state["scheduler"])
    step = state["step"]
    if len(state["rng"]) == info.world_size:
        ck.restore_rng(state["rng"][info.rank])
    else:  # a different process count cannot replay the same RNG streams; stay seeded at least
        ck.seed_everything(_derived_seed(seed, info.rank, step))
        if info.is_main:
            print(f"warning: {ckpt_path} was written by {len(state['rng'])} processes, now "
                  f"{info.world_size}; the resumed run will not match an uninterrupted one", file=sys.stderr)
    if info.is_main:
        print(f"resuming from {ckpt_path} at step {step}", file=sys.stderr, flush=True)
    return step, state["epoch"], state["batch_in_epoch"], float(state.get("loss", float("nan")))


def _make_loader(dataset: Dataset, info: dd.DistInfo, cfg: TrainConfig, num_workers: int, seed: int,
                 local_batch: int, collate_fn) -> tuple[DataLoader, _ResumableSampler, torch.Generator]:
    """This rank's loader; the sampler's order depends on (seed, epoch) only."""
    sampler = _ResumableSampler(dataset, num_replicas=info.world_size, rank=info.rank, shuffle=True,
                                seed=seed, drop_last=True)
    sampler.keyed = num_workers > 0
    generator = torch.Generator()
    loader = DataLoader(_SeededSamples(dataset) if sampler.keyed else dataset, batch_size=local_batch,
                        sampler=sampler, drop_last=True, num_workers=num_workers, collate_fn=collate_fn,
                        worker_init_fn=_seed_worker, generator=generator, pin_memory=info.device.type == "cuda")
    if len(loader) == 0:
        raise ConfigError(f"batch_size: global batch {cfg.batch_size} is larger than the dataset "
                          f"({len(dataset)} samples)")
    return loader, sampler, generator
