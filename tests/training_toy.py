"""A toy training run for tests of ``depthcast.training``: a tiny MLP on 64 fixed synthetic samples.

Run as a script (alone or under torchrun) or import :func:`main`. Test hooks:
``TOY_KILL_AT_STEP=N`` makes the process SIGKILL itself right after step N (a real, uncatchable
kill); ``TOY_STOP_AT_STEP=N`` raises :class:`ToyStop` there instead (for in-process tests);
``--per-rank-dir`` gives each rank its own run directory (to prove only rank 0 writes);
``--nan-at-step N`` makes the loss NaN at step N. Rank 0 prints ``RESULT {json}`` last.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset

torch.set_num_threads(1)  # 2-process runs on a 2-core machine: one thread each

from depthcast.config import RuntimeConfig, TrainConfig  # noqa: E402
from depthcast.training import NonFiniteLossError, fit, seed_everything  # noqa: E402

# the toy runs in one thread on the CPU, deterministically (what params.yaml's runtime section says for a stage)
RUNTIME = RuntimeConfig(device="cpu", num_workers=0, deterministic=True, threads=1, cpu_capability="auto")

N_SAMPLES, N_IN = 64, 4


class ToyStop(RuntimeError):
    """An in-process stand-in for a kill."""


class ToyDataset(Dataset):
    """y = x·w + 0.1 noise, fixed by its own generator; ``augment`` adds input jitter drawn from
    the torch, NumPy and ``random`` global RNGs, so resume must restore all three."""

    def __init__(self, augment: bool = False):
        g = torch.Generator().manual_seed(1234)
        self.x = torch.randn(N_SAMPLES, N_IN, generator=g)
        w = torch.randn(N_IN, 1, generator=g)
        self.y = self.x @ w + 0.1 * torch.randn(N_SAMPLES, 1, generator=g)
        self.augment = augment

    def __len__(self) -> int:
        return N_SAMPLES

    def __getitem__(self, i: int):
        x = self.x[i]
        if self.augment:
            x = x + 0.01 * torch.randn(N_IN) + 0.01 * float(np.random.randn()) + 0.01 * random.random()
        return x, self.y[i]


def build_model(dropout: float) -> nn.Module:
    return nn.Sequential(nn.Linear(N_IN, 16), nn.Tanh(), nn.Dropout(dropout), nn.Linear(16, 1))


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    p.add_argument("--run-dir", required=True)
    p.add_argument("--max-steps", type=int, default=20)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--checkpoint-every", type=int, default=5)
    p.add_argument("--log-every", type=int, default=2)
    p.add_argument("--num-workers", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=1e-2)
    p.add_argument("--dropout", type=float, default=0.2)
    p.add_argument("--augment", action="store_true")
    p.add_argument("--nan-at-step", type=int, default=0)
    p.add_argument("--per-rank-dir", action="store_true")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    args = parse(argv)
    cfg = TrainConfig(batch_size=args.batch_size, lr=args.lr, weight_decay=1e-4, max_steps=args.max_steps,
                      checkpoint_every=args.checkpoint_every, log_every=args.log_every)
    runtime = RUNTIME.model_copy(update=dict(num_workers=args.num_workers))
    seed_everything(args.seed)  # model init is the caller's, so seed before building
    model = build_model(args.dropout)
    calls = {"n": 0}

    def loss_fn(net: nn.Module, batch):
        x, y = batch
        calls["n"] += 1
        pred = net(x)
        loss = nn.functional.mse_loss(pred, y)
        if args.nan_at_step and calls["n"] == args.nan_at_step:  # fresh runs only: calls == step
            loss = loss * float("nan")
        return loss, {"abs_err": (pred - y).abs().mean().detach()}

    kill_at = int(os.environ.get("TOY_KILL_AT_STEP", "0"))
    stop_at = int(os.environ.get("TOY_STOP_AT_STEP", "0"))

    def on_step_end(step: int, loss: float) -> None:
        if kill_at and step == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        if stop_at and step == stop_at:
            raise ToyStop(f"stopped at step {step}")

    rank = int(os.environ.get("RANK", "0"))
    run_dir = os.path.join(args.run_dir, f"rank{rank}") if args.per_rank_dir else args.run_dir
    result = fit(model, loss_fn, ToyDataset(args.augment), cfg, run_dir, seed=args.seed, runtime=runtime,
                 on_step_end=on_step_end)
    if rank == 0:
        print("RESULT " + json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    try:
        main()
    except NonFiniteLossError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(3)
