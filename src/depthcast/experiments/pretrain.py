"""A stand-in for the thesis's ImageNet initialisation: an encoder pre-trained once on the synthetic
object crops (the CIFAR-10 stand-in: 10 classes of objects of the same rendered world).

The task is classification only: no depth, no geometry, no driving frame is seen. The weights
(``runs/pretrain/<encoder>/model.safetensors``) are a local file like any ImageNet checkpoint a
user might name in ``chN.model.encoder_weights``; tables say which initialisation a row used.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import timm
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from depthcast import layout
from depthcast.config import Params
from depthcast.data.formats import cifar10
from depthcast.models.encoders import INPUT_MEAN, INPUT_STD
from depthcast.training import fit

RUNS = layout.run_dir("pretrain")


class Crops(Dataset):
    """Object crops resized to ``size`` with random translation (4 px at 32 px) and flips."""

    def __init__(self, images: np.ndarray, labels: np.ndarray, size: int, augment: bool):
        self.images = torch.from_numpy(images).permute(0, 3, 1, 2).contiguous()  # uint8 (N, 3, 32, 32)
        self.labels = torch.from_numpy(labels.astype(np.int64))
        self.size, self.augment = size, augment

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, i: int):
        x = self.images[i].float()[None] / 255
        if self.augment:
            dx, dy = torch.randint(-4, 5, (2,)).tolist()
            x = torch.roll(F.pad(x, (4, 4, 4, 4), mode="reflect"), (dy, dx), dims=(2, 3))[..., 4:-4, 4:-4]
            if torch.rand(()) < 0.5:
                x = x.flip(-1)
        if self.size != x.shape[-1]:
            x = F.interpolate(x, size=(self.size, self.size), mode="bilinear", align_corners=False)
        return {"image": x[0], "label": self.labels[i]}


def _normalised(x: torch.Tensor) -> torch.Tensor:
    # as the depth encoders normalise their input, so that the features transfer as they are
    return (x - INPUT_MEAN) / INPUT_STD


def _loss_fn(model, batch):
    logits = model(_normalised(batch["image"]))
    loss = F.cross_entropy(logits, batch["label"])
    return loss, {"accuracy": (logits.argmax(1) == batch["label"]).float().mean()}


def train(params: Params, name: str | None = None) -> dict:
    """Pre-train ``params.pretrain.encoder`` into ``runs/pretrain/<encoder>``; returns fit's metrics."""
    cfg = params.pretrain
    root = params.data.root("cifar10")
    x_train, y_train = cifar10.read_cifar10(root, train=True)
    x_test, y_test = cifar10.read_cifar10(root, train=False)
    test = Crops(x_test, y_test, cfg.size, augment=False)
    torch.manual_seed(params.seed)
    model = timm.create_model(cfg.encoder, pretrained=False, num_classes=10)

    def validate(m) -> dict[str, float]:
        correct = 0
        for k in range(0, len(test), 256):
            batch = [test[i] for i in range(k, min(k + 256, len(test)))]
            logits = m(_normalised(torch.stack([b["image"] for b in batch])))
            correct += int((logits.argmax(1) == torch.stack([b["label"] for b in batch])).sum())
        return {"test_accuracy": correct / len(test)}

    def cosine(optimizer):
        return torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=cfg.train.max_steps)

    return fit(model, _loss_fn, Crops(x_train, y_train, cfg.size, augment=True), cfg.train,
               RUNS / cfg.encoder, seed=params.seed, runtime=params.runtime, scheduler_factory=cosine, validate=validate,
               validate_every=cfg.train.max_steps)


def encoder_weights_path(encoder: str) -> Path:
    """Where :func:`train` leaves the weights (a timm classifier; the encoder loader drops its head)."""
    return RUNS / encoder / "model.safetensors"
