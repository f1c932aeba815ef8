"""tab:high_resolution: label→image architectures beyond pix2pix, each ± a contrario.

* ``pix2pixhd`` — pix2pixHD-style: the global ResNet generator (instance norm), a multi-scale
  PatchGAN (``num_d`` scales), LSGAN loss and feature matching (λ_FM);
* ``spade``     — SPADE-style: spatially-adaptive normalisation generator, multi-scale PatchGAN,
  hinge loss and feature matching;
* ``cc_fpse``   — CC-FPSE-style: the SPADE generator with the feature-pyramid
  semantics-embedding discriminator, hinge loss and feature matching.

No perceptual (VGG) loss: no ImageNet weights offline. Each pair (baseline, a contrario) shares
seed, networks, losses and steps; the a contrario weights are strategy 1. Scored on the
validation labels by the frozen segmenter (mIoU, PA) and FID in its feature space.
"""

from __future__ import annotations

import numpy as np

from depthcast.config import Params
from depthcast.data.formats.cityscapes import NUM_TRAIN_CLASSES
from depthcast.io import write_npz
from depthcast.losses.acontrario import lambdas
from depthcast.models.gan import ResnetGenerator, to_gan
from depthcast.models.pix2pix import MultiscalePatchD, count_parameters
from depthcast.models.spade import FpseDiscriminator, SpadeGenerator
from depthcast.training import choose_device, seed_everything

from .common import (RUNS, Objective, PairedCGAN, PairedDataset, load_cityscapes, metrics_path, one_hot,
                     samples_path, to_uint8, train_cgan, write_json)
from .segmenter import Scorer, generate_images

LOSSES = {"pix2pixhd": "lsgan", "spade": "hinge", "cc_fpse": "hinge"}
N_SAMPLES = 4


def build(p: Params, arch: str, seed: int) -> PairedCGAN:
    c = p.ch3.high_resolution
    seed_everything(seed)
    C = NUM_TRAIN_CLASSES
    if arch == "pix2pixhd":
        G = ResnetGenerator(C, 3, c.ngf, c.n_blocks, n_downsampling=3, norm="instance")
        D = MultiscalePatchD(C, 3, c.ndf, c.d_layers, c.num_d, norm="instance")
    elif arch == "spade":
        G = SpadeGenerator(C, 3, c.ngf, c.n_up)
        D = MultiscalePatchD(C, 3, c.ndf, c.d_layers, c.num_d, norm="instance")
    elif arch == "cc_fpse":
        G = SpadeGenerator(C, 3, c.ngf, c.n_up)
        D = FpseDiscriminator(C, 3, c.ndf, levels=3)
    else:
        raise ValueError(f"unknown architecture {arch!r}")
    return PairedCGAN(G, D)


def run(p: Params) -> dict:
    cfg = p.ch3
    c = cfg.high_resolution
    device = choose_device(p.runtime.device)
    train, val = load_cityscapes(p, "train"), load_cityscapes(p, "val")
    scorer = Scorer(p, val, device)
    dataset = PairedDataset(one_hot(train.labels), to_gan(train.images), cfg.gan.jitter, nearest=(True, False))
    x_val = one_hot(val.labels)
    result = {"models": {}, "real_val": scorer.real,
              "_meta": {"size": [cfg.city_height, cfg.city_width], "steps": c.train.max_steps,
                        "batch": c.train.batch_size, "losses": LOSSES,
                        "fid_features": "pooled deepest encoder features of the segmenter trained here on the real "
                                        "images (no Inception weights offline)"}}
    samples = {"labels": val.labels[:N_SAMPLES].numpy().astype(np.uint8)}
    for arch in c.architectures:
        for strategy in ("baseline", "strategy1"):
            m = build(p, arch, cfg.seed)
            obj = Objective(lambdas(strategy), LOSSES[arch], feature_matching=c.feature_matching)
            train_cgan(m, dataset, obj, c.train, cfg, p.runtime, RUNS / "high_resolution" / f"{arch}_{strategy}", cfg.seed)
            m.eval()
            gen = generate_images(m.G, x_val, device)
            s = scorer(gen, with_fid=True)
            key = f"{arch}{'_acontrario' if strategy == 'strategy1' else ''}"
            result["models"][key] = {"arch": arch, "acontrario": strategy == "strategy1", **s,
                                     "params_G": count_parameters(m.G), "params_D": count_parameters(m.D)}
            samples[f"fake_{key}"] = to_uint8(gen[:N_SAMPLES])
    write_npz(samples_path("high_resolution"), samples)
    write_json(metrics_path("high_resolution"), result)
    return result
