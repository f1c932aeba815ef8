"""Shared parts of the chapter-3 a contrario experiments: data, the paired cGAN training step
(four pairings), the optimal discriminator of the conditionality test, scoring and result files.

Design choices (stated once, used everywhere):

* A baseline and its a contrario twin differ **only** in the λ weights of D's loss
  (:data:`depthcast.losses.acontrario.LAMBDA_STRATEGIES`): same seed (hence same initial
  weights and the same data order and augmentation), same networks, losses, steps.
* The a contrario pairings are computed and logged for the baseline too (with weight 0, they do
  not enter its loss nor its gradient): the curves of fig:mIoU (a).
* Discriminators use instance norm in the smoke/cpu presets (``ch3.gan.d_norm``): a batch of a
  single pairing (the histograms of fig:dist, the logged a contrario losses of the baseline) is
  then scored exactly as in training. pix2pix's batch norm is kept in the paper preset.
* Runs start afresh (DVC removes a stage's outputs before running it).
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import Dataset
from tqdm import tqdm

from depthcast import layout
from depthcast.config import Ch3Config, Params, RuntimeConfig, TrainConfig
from depthcast.data.formats.cityscapes import IGNORE, NUM_TRAIN_CLASSES, CityscapesReader
from depthcast.errors import UserError
from depthcast.io import atomic_write_json
from depthcast.losses.acontrario import (PAIRINGS, Lambdas, acontrario_conditions, discriminator_loss,
                                         generator_adversarial_loss, judged_real)
from depthcast.models.pix2pix import DOut, feature_matching_loss
from depthcast.training import choose_device
from depthcast.training.adversarial import fit_alternating, linear_decay

CHAPTER = "ch3"
RUNS = layout.run_dir(CHAPTER)
RESULTS = layout.result_dir(CHAPTER)
EVAL_BATCH = 16
EVAL_SEED = 12345  # the a contrario pairing of the evaluation sets (the same for every model)


def per_image_path(name: str) -> Path:
    return layout.per_image_path(CHAPTER, name)


def per_seed_path(name: str) -> Path:
    return layout.per_seed_path(CHAPTER, name)


def metrics_path(name: str) -> Path:
    return layout.metrics_path(CHAPTER, name)


def samples_path(name: str) -> Path:
    return layout.samples_path(CHAPTER, name)


def write_json(path: Path, data: Any) -> Path:
    return atomic_write_json(path, json.loads(json.dumps(data, default=_jsonable)))


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


# ------------------------------------------------------------------------------------------ data


def resize(img: np.ndarray, size: tuple[int, int], labels: bool = False) -> np.ndarray:
    h, w = size
    if img.shape[:2] == (h, w):
        return img
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_NEAREST if labels else cv2.INTER_AREA)


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 → ``(N, 3, H, W)`` float in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255)


def to_uint8(images01: torch.Tensor) -> np.ndarray:
    return (images01.clamp(0, 1) * 255).round().byte().permute(0, 2, 3, 1).cpu().numpy()


def one_hot(labels: torch.Tensor, num_classes: int = NUM_TRAIN_CLASSES) -> torch.Tensor:
    """``(N, H, W)`` trainIds → ``(N, C, H, W)`` float one-hot; ignored pixels (255) are all zero."""
    valid = labels != IGNORE
    oh = F.one_hot(torch.where(valid, labels, 0).long(), num_classes).permute(0, 3, 1, 2).float()
    return oh * valid[:, None].float()


@dataclass(frozen=True)
class CitySplit:
    images: torch.Tensor      # (N, 3, H, W) in [0, 1]
    labels: torch.Tensor      # (N, H, W) long trainIds (255 ignored)


def load_cityscapes(p: Params, split: str) -> CitySplit:
    cfg = p.ch3
    reader = CityscapesReader(p.data.root("cityscapes"), split)
    if len(reader) == 0:
        raise UserError(f"{p.data.root('cityscapes')}: no {split} images")
    size = (cfg.city_height, cfg.city_width)
    imgs, labs = [], []
    for i in tqdm(range(len(reader)), desc=f"read cityscapes {split}", unit="img", leave=False):
        imgs.append(resize(reader.image(i), size))
        labs.append(resize(reader.train_ids(i), size, labels=True))
    return CitySplit(to_tensor(np.stack(imgs)), torch.from_numpy(np.stack(labs)).long())


def jitter_box(h: int, w: int, factor: float) -> tuple[int, int, int, int, bool]:
    """pix2pix's random jitter: resize to ``factor ×`` the size, crop back at random; random flip.
    Returns (resized h, resized w, top, left, flip), drawn from torch's global RNG."""
    H, W = int(round(h * factor)), int(round(w * factor))
    top = int(torch.randint(0, H - h + 1, ()))
    left = int(torch.randint(0, W - w + 1, ()))
    return H, W, top, left, bool(torch.rand(()) < 0.5)


def apply_jitter(t: torch.Tensor, box, size: tuple[int, int], nearest: bool) -> torch.Tensor:
    """Apply :func:`jitter_box` to a ``(C, H, W)`` tensor."""
    H, W, top, left, flip = box
    h, w = size
    if (H, W) != (h, w):
        mode = "nearest" if nearest else "bilinear"
        kw = {} if nearest else {"align_corners": False}
        t = F.interpolate(t[None].float(), size=(H, W), mode=mode, **kw)[0].to(t.dtype)
    t = t[:, top:top + h, left:left + w]
    return t.flip(-1) if flip else t


class PairedDataset(Dataset):
    """Aligned ``(x, y)`` tensors jittered together; each item also returns ``x`` of another
    sample (``other``), the a contrario condition of a batch of one.

    ``nearest`` says per tensor whether it is a label map (nearest-neighbour resizing).
    """

    def __init__(self, x: torch.Tensor, y: torch.Tensor, jitter: float, nearest: tuple[bool, bool] = (False, False)):
        if len(x) != len(y) or len(x) < 2:
            raise ValueError("a paired dataset needs at least two aligned samples")
        self.x, self.y, self.jitter, self.nearest = x, y, jitter, nearest

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int):
        size = tuple(self.x.shape[-2:])
        j = (i + int(torch.randint(1, len(self.x), ()))) % len(self.x)
        box = jitter_box(*size, self.jitter)
        other = apply_jitter(self.x[j], box, size, self.nearest[0])
        return (apply_jitter(self.x[i], box, size, self.nearest[0]), apply_jitter(self.y[i], box, size, self.nearest[1]),
                other)


# ------------------------------------------------------------------------------------ the cGAN step


class PairedCGAN(nn.Module):
    """A paired cGAN: ``G(x) → y``, ``D(x, y) → DOut``. ``prepare_y`` maps G's raw output to what
    D sees (e.g. the softmax over classes for image→label)."""

    def __init__(self, G: nn.Module, D: nn.Module, prepare_y: Callable[[torch.Tensor], torch.Tensor] | None = None):
        super().__init__()
        self.G, self.D = G, D
        self.prepare_y = prepare_y or (lambda t: t)

    def generate(self, x: torch.Tensor) -> torch.Tensor:
        return self.prepare_y(self.G(x))


@dataclass(frozen=True)
class Objective:
    """Everything D and G minimise, besides the networks."""

    weights: Lambdas
    gan_loss: str = "bce"
    l1: float = 0.0                  # λ_L1 · |y − G(x)|₁ (pix2pix 100)
    feature_matching: float = 0.0    # λ_FM (pix2pixHD / SPADE)
    l1_mask: Callable[[torch.Tensor], torch.Tensor] | None = None   # pixels counted in L1 (y → mask)


def _mean_abs_grad(params) -> float:
    g = [p.grad.abs().mean() for p in params if p.grad is not None]
    return float(torch.stack(g).mean()) if g else 0.0


def four_pairings(D: nn.Module, x: torch.Tensor, y: torch.Tensor, fake: torch.Tensor, x_tilde: torch.Tensor
                  ) -> dict[str, DOut]:
    return {"real_conditional": D(x, y), "generated_conditional": D(x, fake),
            "real_acontrario": D(x_tilde, y), "generated_acontrario": D(x_tilde, fake)}


def d_objective(D: nn.Module, x, y, fake, x_tilde, obj: Objective) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """D's loss on the four pairings (fakes detached), per-pairing losses for the logs."""
    outs = four_pairings(D, x, y, fake.detach(), x_tilde)
    return discriminator_loss({k: v.scores for k, v in outs.items()}, obj.weights, obj.gan_loss)


def cgan_step(m: PairedCGAN, batch, update, obj: Objective) -> dict[str, torch.Tensor | float]:
    """One pix2pix step: G's update (adversarial + L1 (+ feature matching)), then D's on the four
    pairings weighted by ``obj.weights``. Logs every pairing's D loss and the mean absolute
    gradients of G and D (fig:dynamics)."""
    x, y, other = batch
    x_tilde = acontrario_conditions(x, other)
    for p in m.D.parameters():
        p.requires_grad_(False)
    fake = m.generate(x)
    d_fake = m.D(x, fake)
    loss_g = generator_adversarial_loss(d_fake.scores, obj.gan_loss)
    logs: dict[str, torch.Tensor | float] = {"g_adv": loss_g.detach()}
    if obj.l1:
        diff = (fake - y).abs()
        if obj.l1_mask is not None:
            mask = obj.l1_mask(y)
            l1 = (diff * mask).sum() / mask.sum().clamp_min(1) / diff.shape[1]
        else:
            l1 = diff.mean()
        loss_g = loss_g + obj.l1 * l1
        logs["l1"] = l1.detach()
    if obj.feature_matching:
        with torch.no_grad():
            d_real = m.D(x, y)
        fm = feature_matching_loss(d_fake, d_real)
        loss_g = loss_g + obj.feature_matching * fm
        logs["feature_matching"] = fm.detach()
    update("generator", loss_g)
    logs["grad_g"] = _mean_abs_grad(m.G.parameters())
    for p in m.D.parameters():
        p.requires_grad_(True)
    loss_d, pair = d_objective(m.D, x, y, fake, x_tilde, obj)
    update("discriminator", loss_d)
    logs["grad_d"] = _mean_abs_grad(m.D.parameters())
    logs.update({f"d_{k}": v for k, v in pair.items()})
    return logs


def adam_pair(m: PairedCGAN, train: TrainConfig, cfg: Ch3Config):
    betas = (cfg.gan.beta1, 0.999)
    opts = {"generator": torch.optim.Adam(m.G.parameters(), lr=train.lr, betas=betas),
            "discriminator": torch.optim.Adam(m.D.parameters(), lr=train.lr, betas=betas)}
    scheds = {n: torch.optim.lr_scheduler.LambdaLR(o, linear_decay(train.max_steps, cfg.gan.decay_from))
              for n, o in opts.items()}
    return opts, scheds


def fresh_run_dir(run_dir: Path) -> None:
    """Remove a previous run's folder: the snapshots and histories of a run are kept in memory, so
    a run is never resumed half-way (DVC removes the stage's outputs before it runs anyway)."""
    import shutil

    if run_dir.exists():
        shutil.rmtree(run_dir)


@dataclass
class Snapshot:
    step: int
    G: dict
    D: dict


def train_cgan(m: PairedCGAN, dataset: Dataset, obj: Objective, train: TrainConfig, cfg: Ch3Config,
               runtime: RuntimeConfig, run_dir: Path, seed: int, evaluate: Callable[[PairedCGAN, int], dict] | None = None, eval_every: int = 0,
               snapshot_at: tuple[int, ...] = ()) -> tuple[dict, list[dict], list[Snapshot]]:
    """Train with :func:`fit_alternating`; ``evaluate(m, step)`` every ``eval_every`` steps (and
    at step 0 and the end) gives the history; ``snapshot_at`` steps keep copies of G and D."""
    device = choose_device(runtime.device)
    m.to(device)
    fresh_run_dir(run_dir)
    opts, scheds = adam_pair(m, train, cfg)
    history: list[dict] = []
    snaps: list[Snapshot] = []

    def run_eval(step: int) -> None:
        if evaluate is None:
            return
        was = m.training
        m.eval()
        with torch.no_grad():
            history.append({"step": step, **evaluate(m, step)})
        m.train(was)

    def on_step_end(step: int, _loss: float) -> None:
        if step in snapshot_at:
            snaps.append(Snapshot(step, copy.deepcopy(m.G.state_dict()), copy.deepcopy(m.D.state_dict())))
        if evaluate is not None and eval_every and (step % eval_every == 0 or step == train.max_steps):
            run_eval(step)

    run_eval(0)
    result = fit_alternating(m, opts, lambda mm, b, u: cgan_step(mm, b, u, obj), dataset, train, run_dir, seed=seed,
                             runtime=runtime, schedulers=scheds, on_step_end=on_step_end)
    if evaluate is not None and (not history or history[-1]["step"] != train.max_steps):
        run_eval(train.max_steps)
    return result, history, snaps


# ------------------------------------------------------------------------- the conditionality test


def optimal_discriminator(G: nn.Module, D: nn.Module, dataset: Dataset, obj: Objective, steps: int, lr: float,
                          batch_size: int, seed: int, prepare_y=None, beta1: float = 0.5) -> tuple[nn.Module, list[float]]:
    """eq:optimaldiscrim: G frozen, D (a copy, continuing from its trained weights) trained for
    ``steps`` more updates on the model's *own* D objective ``obj`` (the baseline's has no a
    contrario term). Returns the trained copy and its loss per step (fig:dynamics b)."""
    prepare_y = prepare_y or (lambda t: t)
    G = copy.deepcopy(G).eval()
    for p in G.parameters():
        p.requires_grad_(False)
    D = copy.deepcopy(D).train()
    for p in D.parameters():
        p.requires_grad_(True)
    device = next(D.parameters()).device
    opt = torch.optim.Adam(D.parameters(), lr=lr, betas=(beta1, 0.999))
    gen = torch.Generator().manual_seed(seed)
    losses = []
    n = len(dataset)
    for _ in tqdm(range(steps), desc="optimal D", unit="step", leave=False):
        idx = torch.randperm(n, generator=gen)[:batch_size].tolist()
        items = [dataset[i] for i in idx]
        x, y, other = (torch.stack([it[k] for it in items]).to(device) for k in range(3))
        with torch.no_grad():
            fake = prepare_y(G(x))
        loss, _ = d_objective(D, x, y, fake, acontrario_conditions(x, other, gen), obj)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss))
    D.eval()
    return D, losses


@torch.no_grad()
def pairing_scores(G: nn.Module, D: nn.Module, x: torch.Tensor, y: torch.Tensor, x_tilde: torch.Tensor,
                   prepare_y=None) -> dict[str, np.ndarray]:
    """D's last-layer patch scores ``f(x, y)`` (eq:discriminator, before the activation) on each
    of the four pairings of an evaluation set: pairing → ``(N, P)`` (P patches of the finest map)."""
    prepare_y = prepare_y or (lambda t: t)
    device = next(D.parameters()).device
    out: dict[str, list] = {k: [] for k in PAIRINGS}
    was_g, was_d = G.training, D.training
    G.eval(), D.eval()
    for i in range(0, len(x), EVAL_BATCH):
        xb, yb, tb = (t[i:i + EVAL_BATCH].to(device) for t in (x, y, x_tilde))
        fake = prepare_y(G(xb))
        for k, o in four_pairings(D, xb, yb, fake, tb).items():
            out[k].append(o.scores[0].flatten(1).cpu())
    G.train(was_g), D.train(was_d)
    return {k: torch.cat(v).numpy() for k, v in out.items()}


def fixed_acontrario(x: torch.Tensor) -> torch.Tensor:
    """The evaluation set's a contrario conditions: one fixed derangement (:data:`EVAL_SEED`)."""
    return acontrario_conditions(x, None, torch.Generator().manual_seed(EVAL_SEED))


def decision_summary(scores: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per pairing: share of patches judged real, share of images judged real (majority of their
    patches), mean score."""
    out = {}
    for k, s in scores.items():
        real = judged_real(torch.from_numpy(s)).numpy()
        out[k] = {"patches_judged_real": float(real.mean()), "images_judged_real": float((real.mean(1) > 0.5).mean()),
                  "mean_score": float(s.mean())}
    return out


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(a score of ``pos`` > a score of ``neg``) (ties count one half): the area under the ROC curve."""
    pos, neg = np.sort(np.ravel(pos)), np.sort(np.ravel(neg))
    below = np.searchsorted(neg, pos, side="left")
    ties = np.searchsorted(neg, pos, side="right") - below
    return float((below + 0.5 * ties).sum() / (len(pos) * len(neg)))


def separation(scores: dict[str, np.ndarray]) -> dict[str, float]:
    """Does D tell a conditional pair from its a contrario twin (same y, another sample's x)?

    ``auc_real`` / ``auc_generated``: AUC of the patch scores of (x, y) against (x̃, y), and of
    (x, G(x)) against (x̃, G(x)) — 0.5 for a D that ignores x, 1 for a perfectly conditional one;
    ``paired_preference``: share of images whose mean score is higher with their own condition.
    Unlike the share of a contrario pairs rejected, these cannot be raised by a D that simply
    calls everything fake.
    """
    rc, rac = scores["real_conditional"], scores["real_acontrario"]
    return {"auc_real": auc(rc, rac), "auc_generated": auc(scores["generated_conditional"], scores["generated_acontrario"]),
            "paired_preference": float((rc.mean(1) > rac.mean(1)).mean())}


def histogram(scores: dict[str, np.ndarray], bins: int = 40) -> dict[str, Any]:
    """Shared-edge histograms of the four pairings' patch scores (fig:dist)."""
    allv = np.concatenate([s.ravel() for s in scores.values()])
    lo, hi = float(np.percentile(allv, 0.5)), float(np.percentile(allv, 99.5))
    if not math.isfinite(lo) or hi <= lo:
        lo, hi = lo - 1, lo + 1
    edges = np.linspace(lo, hi, bins + 1)
    return {"edges": edges.tolist(),
            **{k: np.histogram(np.clip(s.ravel(), lo, hi), edges)[0].tolist() for k, s in scores.items()}}


# -------------------------------------------------------------------------------------- scoring


@torch.no_grad()
def batched(fn, x: torch.Tensor, device: torch.device, batch: int = EVAL_BATCH) -> torch.Tensor:
    return torch.cat([fn(x[i:i + batch].to(device)).cpu() for i in range(0, len(x), batch)])


def load_weights(module: nn.Module, path: Path, prefix: str = "") -> nn.Module:
    from depthcast.experiments.ch3_adapter import load_weights as _load

    return _load(module, path, prefix)
