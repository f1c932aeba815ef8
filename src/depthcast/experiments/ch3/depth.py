"""Image→depth on the NYUv2 stand-in (tab:Depth_stat, fig:depth_qualitative, fig:collapse).

pix2pix with the thesis's depth generator (ResNet, 1 channel, ReLU) and a 70×70 PatchGAN,
baseline vs a contrario, ``ch3.depth.seeds`` seeds each (the twin of seed s starts from the same
weights and sees the same batches). Depth enters the networks as ``depth / max_depth``.
Evaluation on the official-split test frames, no median scaling (pix2pix predicts metric
depth): per image RMSE log, si-log, log10, AbsRel over GT > min_depth, predictions clamped to
[min_depth, max_depth]; then averaged over images → one row per seed in
``results/ch3/per_seed/depth_pix2pix{,_acontrario}.csv``.

NDB/K (fig:collapse): K-means with K bins on non-overlapping patches of the *training* depth
maps; at every ``eval_every`` steps, the generated test depth maps' patches are binned and
compared with the training proportions. The real test maps' NDB/K is the floor (different
images, same distribution).
"""

from __future__ import annotations

import numpy as np
import torch

from depthcast.config import Params
from depthcast.data.formats.nyu_v2 import read_nyu_labeled, read_nyu_splits
from depthcast.errors import UserError
from depthcast.io import write_csv, write_npz
from depthcast.losses.acontrario import lambdas
from depthcast.metrics.gan import fit_bins, ndb, nyu_depth_errors, patches
from depthcast.models.gan import to_gan
from depthcast.models.pix2pix import ConditionalPatchD, depth_resnet_generator
from depthcast.training import choose_device, seed_everything

from .common import (RUNS, Objective, PairedCGAN, PairedDataset, batched, metrics_path, per_image_path, per_seed_path,
                     resize, samples_path, to_tensor, train_cgan, write_json)

MODELS = {"depth_pix2pix": "baseline", "depth_pix2pix_acontrario": "strategy1"}
N_SAMPLES = 4


def load_nyu(p: Params):
    cfg = p.ch3.depth
    root = p.data.root("nyu_v2")
    mat, splits = root / "nyu_depth_v2_labeled.mat", root / "splits.mat"
    if not mat.is_file():
        raise UserError(f"{mat}: not found (run the prepare_nyu_v2 stage)")
    train_idx, test_idx = read_nyu_splits(splits)
    out = {}
    for name, idx in (("train", train_idx), ("test", test_idx)):
        d = read_nyu_labeled(mat, idx)
        size = (cfg.height, cfg.width)
        images = np.stack([resize(im, size) for im in d["images"]])
        depths = np.stack([resize(dp, size, labels=True) for dp in d["depths"]]).astype(np.float32)
        out[name] = (to_tensor(images), torch.from_numpy(depths))
    return out


def build(p: Params, seed: int) -> PairedCGAN:
    c, g = p.ch3.depth, p.ch3.gan
    seed_everything(seed)
    G = depth_resnet_generator(3, c.ngf, c.n_blocks, dropout=g.dropout, norm="batch")
    D = ConditionalPatchD(3, 1, c.ndf, c.d_layers, norm=g.d_norm)
    return PairedCGAN(G, D)


def predict(m: PairedCGAN, images01: torch.Tensor, max_depth: float, device) -> torch.Tensor:
    """Metric depth ``(N, H, W)`` (not clamped)."""
    return batched(lambda x: m.G(to_gan(x))[:, 0] * max_depth, images01, device)


def per_image_errors(gt: np.ndarray, pred: np.ndarray, min_depth: float, max_depth: float) -> list[dict]:
    rows = []
    for i, (g, pr) in enumerate(zip(gt, pred)):
        valid = g > min_depth
        rows.append({"item": i, **nyu_depth_errors(g[valid], np.clip(pr[valid], min_depth, max_depth))})
    return rows


def run(p: Params) -> dict:
    cfg = p.ch3
    c = cfg.depth
    data = load_nyu(p)
    (xtr, dtr), (xte, dte) = data["train"], data["test"]
    device = choose_device(p.runtime.device)
    ytr = (dtr / c.max_depth).clamp(0, 1)[:, None]
    dataset = PairedDataset(to_gan(xtr), ytr, cfg.gan.jitter)
    # NDB bins from the training depth maps (normalised), fixed for every run
    train_patches = patches(ytr[:, 0].numpy(), c.ndb_patch)
    bins = fit_bins(train_patches, c.ndb_bins, seed=cfg.seed)
    train_bins = bins.predict(train_patches)
    real_test_ndb = ndb(train_bins, bins.predict(patches((dte / c.max_depth).clamp(0, 1).numpy(), c.ndb_patch)),
                        c.ndb_bins)[1]

    def evaluate(m, step):
        pred = predict(m, xte, c.max_depth, device).numpy()
        gen_bins = bins.predict(patches(np.clip(pred / c.max_depth, 0, 1), c.ndb_patch))
        return {"ndb_k": ndb(train_bins, gen_bins, c.ndb_bins)[1]}

    result = {"models": {}, "real_test_ndb_k": real_test_ndb,
              "_meta": {"size": [c.height, c.width], "train": len(xtr), "test": len(xte), "seeds": c.seeds,
                        "steps": c.train.max_steps, "ndb_bins": c.ndb_bins, "ndb_patch": c.ndb_patch}}
    samples = {"image": (xte[:N_SAMPLES].permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8),
               "gt": dte[:N_SAMPLES].numpy()}
    best = {}
    for name, strategy in MODELS.items():
        rows, curves = [], []
        obj = Objective(lambdas(strategy), c.gan_loss, l1=c.l1)
        for seed in range(cfg.seed, cfg.seed + c.seeds):
            m = build(p, seed)
            _, history, _ = train_cgan(m, dataset, obj, c.train, cfg, p.runtime, RUNS / "depth" / f"{name}_seed{seed}", seed,
                                       evaluate=evaluate, eval_every=c.eval_every)
            m.eval()
            pred = predict(m, xte, c.max_depth, device).numpy()
            per_img = per_image_errors(dte.numpy(), pred, c.min_depth, c.max_depth)
            mean = {k: float(np.mean([r[k] for r in per_img])) for k in per_img[0] if k != "item"}
            rows.append({"seed": seed, **mean, "ndb_k": history[-1]["ndb_k"]})
            curves.append(history)
            if name not in best or mean["rmse_log"] < best[name][0]:
                best[name] = (mean["rmse_log"], seed, per_img, pred[:N_SAMPLES])
        write_csv(per_seed_path(name), rows)
        _, bseed, per_img, pred_s = best[name]
        write_csv(per_image_path(name), per_img)   # the best seed's test images (by RMSE log)
        samples[f"pred_{name}"] = pred_s.astype(np.float32)
        keys = [k for k in rows[0] if k != "seed"]
        result["models"][name] = {
            "strategy": strategy, "best_seed": bseed,
            "mean": {k: float(np.mean([r[k] for r in rows])) for k in keys},
            "std": {k: float(np.std([r[k] for r in rows], ddof=1)) if len(rows) > 1 else 0.0 for k in keys},
            "ndb_curves": curves,
        }
    write_npz(samples_path("depth"), samples)
    write_json(metrics_path("depth"), result)
    return result
