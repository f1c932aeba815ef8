"""The frozen segmenter that scores generated street images (label→image and tab:high_resolution).

A DeepLabV3+ (:mod:`depthcast.models.segmentation`) trained on the *real* rendered Cityscapes
stand-in training images (cross-entropy, flips), then frozen: mIoU / PA of generated validation
images against the labels they were generated from; its pooled deepest encoder features are the
FID's feature space (no Inception weights offline).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from depthcast.config import Params
from depthcast.data.formats.cityscapes import NUM_TRAIN_CLASSES
from depthcast.metrics.gan import frechet_distance
from depthcast.metrics.segmentation import IGNORE_INDEX, confusion_matrix, scores
from depthcast.models.gan import from_gan
from depthcast.models.segmentation import DeepLabV3Plus, freeze
from depthcast.training import WEIGHTS_NAME, fit, seed_everything

from .common import RUNS, CitySplit, batched, load_cityscapes, load_weights

SEG_DIR = RUNS / "segmenter"


def build_segmenter(p: Params) -> DeepLabV3Plus:
    s = p.ch3.segmenter
    return DeepLabV3Plus(NUM_TRAIN_CLASSES, encoder=s.encoder, encoder_width=s.encoder_width,
                         aspp_rates=tuple(s.aspp_rates), decoder_channels=s.decoder_channels,
                         output_stride=s.output_stride)


def train_segmenter(p: Params) -> dict:
    cfg = p.ch3
    train = load_cityscapes(p, "train")
    seed_everything(cfg.seed)
    model = build_segmenter(p)

    class Flipped(torch.utils.data.Dataset):
        def __len__(self):
            return len(train.images)

        def __getitem__(self, i):
            img, lab = train.images[i], train.labels[i]
            if float(torch.rand(())) < 0.5:
                img, lab = img.flip(-1), lab.flip(-1)
            return img, lab

    def loss_fn(net, batch):
        images, labels = batch
        logits = net(images)
        return F.cross_entropy(logits, labels, ignore_index=IGNORE_INDEX), {}

    result = fit(model, loss_fn, Flipped(), cfg.segmenter.train, SEG_DIR, seed=cfg.seed, runtime=p.runtime)
    val = load_cityscapes(p, "val")
    seg = freeze(model)
    pred = batched(lambda x: seg(x).argmax(1), val.images, torch.device("cpu"))
    result["val_real"] = scores(confusion_matrix(pred, val.labels, NUM_TRAIN_CLASSES))
    return result


def frozen_segmenter(p: Params, device) -> DeepLabV3Plus:
    return freeze(load_weights(build_segmenter(p), SEG_DIR / WEIGHTS_NAME)).to(device)


def seg_features(seg: DeepLabV3Plus, images01: torch.Tensor) -> torch.Tensor:
    """The segmenter's pooled deepest encoder features: the FID's feature space here."""
    return seg.pooled_features(images01)


class Scorer:
    """Scores generated street images with the frozen segmenter: per-image and set-level
    segmentation scores against the generating labels, and FID against the real validation images."""

    def __init__(self, p: Params, val: CitySplit, device):
        self.seg, self.val, self.device = frozen_segmenter(p, device), val, device
        self.real_feats = batched(lambda x: seg_features(self.seg, x), val.images, device).numpy()
        pred = batched(lambda x: self.seg(x).argmax(1), val.images, device)
        self.real = scores(confusion_matrix(pred, val.labels, NUM_TRAIN_CLASSES))

    def __call__(self, images01: torch.Tensor, per_image: bool = False, with_fid: bool = False) -> dict:
        pred = batched(lambda x: self.seg(x).argmax(1), images01, self.device)
        out = scores(confusion_matrix(pred, self.val.labels, NUM_TRAIN_CLASSES))
        if with_fid:
            out["fid"] = frechet_distance(self.real_feats,
                                          batched(lambda x: seg_features(self.seg, x), images01, self.device).numpy())
        if per_image:
            out["per_image"] = [{"item": i, **scores(confusion_matrix(pr, lab, NUM_TRAIN_CLASSES))}
                                for i, (pr, lab) in enumerate(zip(pred, self.val.labels))]
        return out


def generate_images(G, x_onehot: torch.Tensor, device) -> torch.Tensor:
    return batched(lambda x: from_gan(G(x)).clamp(0, 1), x_onehot, device)
