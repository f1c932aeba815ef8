"""Image→label on the Cityscapes stand-in (tab:seg_table, fig:city, fig:seg_qualitative).

pix2pix's U-Net with ``C = 19`` output channels and a softmax over the classes (thesis appendix):
D sees ``(image, class probabilities)``, real pairs the one-hot labels (ignored pixels all zero).
The generator's L1 term (λ 100) is between its probabilities and the one-hot labels on the
labelled pixels. Baseline vs a contrario (strategy 1), same seed; validation PA, mean accuracy,
frequency-weighted IoU and mIoU of the argmax, per image and over the set, and mIoU over training.
"""

from __future__ import annotations

import numpy as np
import torch

from depthcast.config import Params
from depthcast.data.formats.cityscapes import NUM_TRAIN_CLASSES
from depthcast.io import write_csv, write_npz
from depthcast.losses.acontrario import lambdas
from depthcast.metrics.segmentation import confusion_matrix, scores
from depthcast.models.gan import to_gan
from depthcast.models.pix2pix import ConditionalPatchD, UnetGenerator
from depthcast.training import choose_device, seed_everything

from .common import (RUNS, Objective, PairedCGAN, PairedDataset, batched, load_cityscapes, metrics_path, one_hot,
                     per_image_path, samples_path, train_cgan, write_json)

MODELS = {"baseline": "image2label_baseline", "strategy1": "image2label_acontrario"}
N_SAMPLES = 4


def _softmax(logits: torch.Tensor) -> torch.Tensor:
    return logits.softmax(1)


def _labelled(y: torch.Tensor) -> torch.Tensor:
    return y.sum(1, keepdim=True)  # one-hot: 1 on labelled pixels, 0 on ignored ones


def build(p: Params, seed: int) -> PairedCGAN:
    c, g = p.ch3.image2label, p.ch3.gan
    seed_everything(seed)
    G = UnetGenerator(3, NUM_TRAIN_CLASSES, c.ngf, c.num_downs, norm="batch", dropout=g.dropout, activation="none")
    D = ConditionalPatchD(3, NUM_TRAIN_CLASSES, c.ndf, c.d_layers, norm=g.d_norm)
    return PairedCGAN(G, D, prepare_y=_softmax)


def predict(m: PairedCGAN, images01: torch.Tensor, device) -> torch.Tensor:
    return batched(lambda x: m.G(to_gan(x)).argmax(1), images01, device)


def run(p: Params) -> dict:
    cfg = p.ch3
    c = cfg.image2label
    device = choose_device(p.runtime.device)
    train, val = load_cityscapes(p, "train"), load_cityscapes(p, "val")
    dataset = PairedDataset(to_gan(train.images), one_hot(train.labels), cfg.gan.jitter, nearest=(False, True))

    def evaluate(m, step):
        s = scores(confusion_matrix(predict(m, val.images, device), val.labels, NUM_TRAIN_CLASSES))
        return {"miou": s["miou"], "pixel_acc": s["pixel_acc"]}

    result = {"models": {}, "_meta": {"size": [cfg.city_height, cfg.city_width], "steps": c.train.max_steps,
                                      "train": len(train.images), "val": len(val.images)}}
    samples = {"image": (val.images[:N_SAMPLES].permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8),
               "labels": val.labels[:N_SAMPLES].numpy().astype(np.uint8)}
    for strategy, name in MODELS.items():
        m = build(p, cfg.seed)
        obj = Objective(lambdas(strategy), c.gan_loss, l1=c.l1, l1_mask=_labelled)
        _, history, _ = train_cgan(m, dataset, obj, c.train, cfg, p.runtime, RUNS / "image2label" / strategy, cfg.seed,
                                   evaluate=evaluate, eval_every=c.eval_every)
        m.eval()
        pred = predict(m, val.images, device)
        final = scores(confusion_matrix(pred, val.labels, NUM_TRAIN_CLASSES))
        write_csv(per_image_path(name), [{"item": i, **scores(confusion_matrix(pr, lab, NUM_TRAIN_CLASSES))}
                                         for i, (pr, lab) in enumerate(zip(pred, val.labels))])
        result["models"][strategy] = {"final": final, "history": history}
        samples[f"pred_{strategy}"] = pred[:N_SAMPLES].numpy().astype(np.uint8)
    write_npz(samples_path("image2label"), samples)
    write_json(metrics_path("image2label"), result)
    return result
