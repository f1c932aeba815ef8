"""Single-label→image on the CIFAR-10 stand-in (tab:biggan_table).

* ``classifier`` — a small CNN trained on the real training images (the thesis's pre-trained
  ResNet-56 stand-in), then frozen. Its softmax gives the accuracy on generated images and the
  Inception Score; its pooled features the FID (no Inception weights offline).
* ``single_label`` — a BigGAN-style class-conditional GAN (conditional batch norm generator,
  projection discriminator with spectral norm, hinge loss, ``d_steps`` D updates per G update),
  baseline vs a contrario (eq:HingleLoss: the two a contrario pairings use a uniformly drawn
  *other* class as the condition). Scored on ``n_per_class`` generated images per class from
  fixed latents (the same for both models): per image whether the classifier recognises its
  class (``results/ch3/per_image/single_label_{baseline,acontrario}.csv``), IS (10 splits,
  mean ± std) and FID against the real test images.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import Dataset

from depthcast.config import Params
from depthcast.data.formats.cifar10 import NUM_CLASSES, read_cifar10
from depthcast.io import write_csv, write_npz
from depthcast.losses.acontrario import PAIRINGS, acontrario_labels, discriminator_loss, generator_adversarial_loss, lambdas
from depthcast.metrics.gan import frechet_distance, kernel_distance, split_inception_score
from depthcast.models.biggan import BigGanGenerator, Classifier, ProjectionDiscriminator
from depthcast.models.gan import from_gan, to_gan
from depthcast.training import WEIGHTS_NAME, choose_device, fit, seed_everything
from depthcast.training.adversarial import fit_alternating

from .common import (EVAL_SEED, RUNS, adam_pair, batched, fresh_run_dir, load_weights, metrics_path, per_image_path, samples_path,
                     to_tensor, to_uint8, write_json)

CLS_DIR = RUNS / "classifier"
MODELS = {"baseline": "single_label_baseline", "strategy1": "single_label_acontrario"}
N_SAMPLES_PER_CLASS = 4


class Labelled(Dataset):
    def __init__(self, images: torch.Tensor, labels: torch.Tensor, flip: bool = True):
        self.images, self.labels, self.flip = images, labels, flip

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int):
        img = self.images[i]
        if self.flip and float(torch.rand(())) < 0.5:
            img = img.flip(-1)
        return img, self.labels[i]


def load(p: Params, train: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Images ``(N, 3, s, s)`` in [0, 1] at ``ch3.single_label.size`` (area-averaged), labels."""
    images, labels = read_cifar10(p.data.root("cifar10"), train)
    x = to_tensor(images)
    size = p.ch3.single_label.size
    if x.shape[-1] != size:
        x = F.interpolate(x, size=(size, size), mode="area")
    return x, torch.as_tensor(np.asarray(labels), dtype=torch.long)


def train_classifier(p: Params) -> dict:
    cfg = p.ch3
    x, y = load(p, True)
    seed_everything(cfg.seed)
    model = Classifier(NUM_CLASSES, cfg.classifier.width)

    def loss_fn(net, batch):
        images, labels = batch
        logits = net(images)
        return F.cross_entropy(logits, labels), {"acc": (logits.argmax(1) == labels).float().mean().detach()}

    return fit(model, loss_fn, Labelled(x, y), cfg.classifier.train, CLS_DIR, seed=cfg.seed, runtime=p.runtime)


def frozen_classifier(p: Params, device) -> Classifier:
    from depthcast.models.segmentation import freeze

    return freeze(load_weights(Classifier(NUM_CLASSES, p.ch3.classifier.width), CLS_DIR / WEIGHTS_NAME)).to(device)


class ClassGAN(nn.Module):
    def __init__(self, G: nn.Module, D: nn.Module):
        super().__init__()
        self.G, self.D = G, D


def build(p: Params, seed: int) -> ClassGAN:
    c = p.ch3.single_label
    seed_everything(seed)
    return ClassGAN(BigGanGenerator(NUM_CLASSES, c.z_dim, c.g_ch, c.embed_dim, c.n_blocks),
                    ProjectionDiscriminator(NUM_CLASSES, c.d_ch, c.n_blocks))


def step(m: ClassGAN, batch, update, weights, z_dim: int, d_steps: int) -> dict:
    """``d_steps`` D updates on eq:HingleLoss's four pairings, then one G update (−D(c, G(z, c)))."""
    images, labels = batch
    real = to_gan(images)
    logs: dict = {}
    for p in m.D.parameters():
        p.requires_grad_(True)
    for _ in range(d_steps):
        z = torch.randn(len(labels), z_dim, device=labels.device)
        with torch.no_grad():
            fake = m.G(z, labels)
        wrong = acontrario_labels(labels, NUM_CLASSES)
        outs = {"real_conditional": m.D(labels, real), "generated_conditional": m.D(labels, fake),
                "real_acontrario": m.D(wrong, real), "generated_acontrario": m.D(wrong, fake)}
        loss_d, pair = discriminator_loss({k: v.scores for k, v in outs.items()}, weights, "hinge")
        update("discriminator", loss_d)
    logs.update({f"d_{k}": pair[k] for k in PAIRINGS})
    for p in m.D.parameters():
        p.requires_grad_(False)
    z = torch.randn(len(labels), z_dim, device=labels.device)
    loss_g = generator_adversarial_loss(m.D(labels, m.G(z, labels)).scores, "hinge")
    update("generator", loss_g)
    return logs


def fixed_latents(n_per_class: int, z_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(EVAL_SEED)
    labels = torch.arange(NUM_CLASSES).repeat_interleave(n_per_class)
    return torch.randn(len(labels), z_dim, generator=gen), labels


@torch.no_grad()
def generate(G: nn.Module, z: torch.Tensor, labels: torch.Tensor, device) -> torch.Tensor:
    G.eval()
    out = [from_gan(G(z[i:i + 64].to(device), labels[i:i + 64].to(device))).clamp(0, 1).cpu()
           for i in range(0, len(z), 64)]
    return torch.cat(out)


def set_scores(clf: Classifier, images01: torch.Tensor, labels: torch.Tensor, real_feats: np.ndarray, device) -> dict:
    logits = batched(clf, images01, device, 64)
    predicted = logits.argmax(1)
    correct = (predicted == labels).numpy().astype(int)
    is_mean, is_std = split_inception_score(logits.numpy(), splits=10)
    feats = batched(clf.features, images01, device, 64).numpy()
    kid_mean, kid_std = kernel_distance(real_feats, feats)
    return {"accuracy": float(correct.mean()), "is_mean": is_mean, "is_std": is_std,
            "fid": frechet_distance(real_feats, feats), "kid_mean": kid_mean, "kid_std": kid_std,
            "correct": correct, "predicted": predicted.numpy(), "logits": logits.numpy(), "feats": feats}


def set_level_intervals(base: dict, ac: dict, real_feats: np.ndarray, n_boot: int = 200, seed: int = 0) -> dict:
    """Paired percentile-bootstrap intervals (95 %) of the set-level differences, resampling the
    generated items (the same latent/class indices for both models): ``is_improvement`` =
    IS(a contrario) − IS(baseline), ``fid_improvement`` = FID(baseline) − FID(a contrario)
    (> 0: the a contrario model is better)."""
    rng = np.random.default_rng(seed)
    n = len(base["logits"])

    def deltas(idx):
        is_b, is_a = split_inception_score(base["logits"][idx])[0], split_inception_score(ac["logits"][idx])[0]
        return is_a - is_b, frechet_distance(real_feats, base["feats"][idx]) - frechet_distance(real_feats, ac["feats"][idx])

    observed = deltas(np.arange(n))
    boots = np.array([deltas(rng.integers(0, n, n)) for _ in range(n_boot)])
    out = {}
    for k, name in enumerate(("is_improvement", "fid_improvement")):
        lo, hi = np.percentile(boots[:, k], [2.5, 97.5])
        out[name] = {"effect": float(observed[k]), "low": float(lo), "high": float(hi), "n": int(n), "n_boot": n_boot}
    return out


def run(p: Params) -> dict:
    cfg = p.ch3
    c = cfg.single_label
    device = choose_device(p.runtime.device)
    clf = frozen_classifier(p, device)
    x_train, y_train = load(p, True)
    x_test, y_test = load(p, False)
    real_feats = batched(clf.features, x_test, device, 64).numpy()
    real = set_scores(clf, x_test, y_test, real_feats, device)
    train_feats = batched(clf.features, x_train, device, 64).numpy()
    result = {"models": {}, "real_test": {"accuracy": real["accuracy"], "is_mean": real["is_mean"],
                                          "is_std": real["is_std"], "fid_train_vs_test": frechet_distance(real_feats, train_feats),
                                          "kid_train_vs_test": kernel_distance(real_feats, train_feats)[0]},
              "_meta": {"n_per_class": c.n_per_class, "steps": c.train.max_steps, "d_steps": c.d_steps,
                        "features": "classifier trained here on the real images (no Inception weights offline)"}}
    z, labels = fixed_latents(c.n_per_class, c.z_dim)
    keep = np.concatenate([np.arange(k * c.n_per_class, k * c.n_per_class + min(N_SAMPLES_PER_CLASS, c.n_per_class))
                           for k in range(NUM_CLASSES)])
    samples = {"labels": labels[keep].numpy()}
    sets = {}
    for strategy, name in MODELS.items():
        m = build(p, cfg.seed).to(device)
        fresh_run_dir(RUNS / "single_label" / strategy)
        opts, scheds = adam_pair(m, c.train, cfg)
        # BigGAN's CIFAR settings use β1 = 0 and no decay; the cpu preset keeps the chapter's Adam
        w = lambdas(strategy)
        fit_alternating(m, opts, lambda mm, b, u: step(mm, b, u, w, c.z_dim, c.d_steps), Labelled(x_train, y_train),
                        c.train, RUNS / "single_label" / strategy, seed=cfg.seed, runtime=p.runtime,
                        schedulers=scheds)
        imgs = generate(m.G, z, labels, device)
        s = set_scores(clf, imgs, labels, real_feats, device)
        write_csv(per_image_path(name), [{"item": i, "label": int(lab), "predicted": int(pr), "accuracy": int(ok)}
                                         for i, (lab, pr, ok) in enumerate(zip(labels, s["predicted"], s["correct"]))])
        result["models"][strategy] = {k: v for k, v in s.items() if k not in ("correct", "predicted", "logits", "feats")}
        samples[f"fake_{strategy}"] = to_uint8(imgs[keep])
        sets[strategy] = s
    result["comparison"] = set_level_intervals(sets["baseline"], sets["strategy1"], real_feats, seed=cfg.seed)
    write_npz(samples_path("single_label"), samples)
    write_json(metrics_path("single_label"), result)
    return result
