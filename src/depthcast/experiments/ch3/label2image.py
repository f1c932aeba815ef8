"""Label→image on the Cityscapes stand-in: the frozen segmenter that scores generated images,
pix2pix baseline vs a contrario (and the other λ strategies), and the conditionality test.

Stages:

* ``segmenter`` — the frozen DeepLabV3+ of :mod:`.segmenter` (its own module and stage);
* ``label2image`` — pix2pix (U-Net, 70×70 PatchGAN, L1 100) from one-hot labels; runs
  ``baseline``, ``strategy1`` (the a contrario model of the chapter) and the extra λ strategies.
  Logged per step: D's loss on each of the four pairings (fig:mIoU a, b; the baseline's a
  contrario pairings for evaluation only), mean absolute gradients (fig:dynamics a); every
  ``eval_every`` steps the validation mIoU (fig:mIoU c, fig:lambda_choice).
  Conditionality test (fig:dist): at each share of training in ``lengths``, the trained D's and
  an optimal D's (G frozen, eq:optimaldiscrim, trained ``optimal_steps`` more updates on the
  model's own objective) last-layer patch scores on the validation set's four pairings (the a
  contrario conditions: one fixed derangement of the validation labels), their histograms and
  the share of patches / images judged real.
"""

from __future__ import annotations

import numpy as np

from depthcast.config import Params
from depthcast.data.formats.cityscapes import NUM_TRAIN_CLASSES
from depthcast.io import write_csv, write_npz
from depthcast.losses.acontrario import lambdas
from depthcast.models.gan import to_gan
from depthcast.models.pix2pix import ConditionalPatchD, UnetGenerator
from depthcast.training import choose_device, seed_everything

from .common import (RUNS, Objective, PairedCGAN, PairedDataset, decision_summary, separation,
                     fixed_acontrario, histogram, load_cityscapes, metrics_path, one_hot,
                     optimal_discriminator, pairing_scores, per_image_path, samples_path, to_uint8, train_cgan,
                     write_json)
from .segmenter import Scorer, generate_images

BASELINE, ACONTRARIO = "baseline", "strategy1"
RESULT_NAMES = {BASELINE: "label2image_baseline", ACONTRARIO: "label2image_acontrario"}
N_SAMPLES = 4


# ------------------------------------------------------------------------------- label → image


def build_pix2pix(p: Params, seed: int) -> PairedCGAN:
    c, g = p.ch3.label2image, p.ch3.gan
    seed_everything(seed)
    G = UnetGenerator(NUM_TRAIN_CLASSES, 3, c.ngf, c.num_downs, norm="batch", dropout=g.dropout, activation="tanh")
    D = ConditionalPatchD(NUM_TRAIN_CLASSES, 3, c.ndf, c.d_layers, norm=g.d_norm)
    return PairedCGAN(G, D)


def run(p: Params) -> dict:
    cfg = p.ch3
    c = cfg.label2image
    device = choose_device(p.runtime.device)
    train, val = load_cityscapes(p, "train"), load_cityscapes(p, "val")
    scorer = Scorer(p, val, device)
    x_train, y_train = one_hot(train.labels), to_gan(train.images)
    dataset = PairedDataset(x_train, y_train, cfg.gan.jitter, nearest=(True, False))
    x_val, y_val = one_hot(val.labels), to_gan(val.images)
    x_val_tilde = fixed_acontrario(x_val)
    steps = c.train.max_steps
    lengths = sorted({max(1, int(round(f * steps))) for f in c.lengths})

    def evaluate(m, step):
        s = scorer(generate_images(m.G, x_val, device))
        return {"miou": s["miou"], "pixel_acc": s["pixel_acc"]}

    result = {"models": {}, "real_val": scorer.real,
              "_meta": {"size": [cfg.city_height, cfg.city_width], "train": len(x_train), "val": len(x_val),
                        "steps": steps, "lengths": lengths, "optimal_steps": c.optimal_steps,
                        "fid_features": "pooled deepest encoder features of the segmenter trained here on the real "
                                        "images (no Inception weights offline)"}}
    conditionality = {"_meta": {"lengths": lengths, "optimal_steps": c.optimal_steps, "val_images": len(x_val),
                                "decision": "a patch is judged real when D's logit > 0; an image when most of its "
                                            "patches are"}, "models": {}}
    samples = {"labels": val.labels[:N_SAMPLES].numpy().astype(np.uint8), "real": to_uint8(val.images[:N_SAMPLES])}
    for strategy in [BASELINE, ACONTRARIO, *c.strategies]:
        obj = Objective(lambdas(strategy), c.gan_loss, l1=c.l1)
        m = build_pix2pix(p, cfg.seed)
        _, history, snaps = train_cgan(m, dataset, obj, c.train, cfg, p.runtime, RUNS / "label2image" / strategy, cfg.seed,
                                       evaluate=evaluate, eval_every=c.eval_every,
                                       snapshot_at=tuple(lengths) if strategy in (BASELINE, ACONTRARIO) else ())
        m.eval()
        gen = generate_images(m.G, x_val, device)
        final = scorer(gen, per_image=True, with_fid=True)
        per_img = final.pop("per_image")
        result["models"][strategy] = {"final": final, "history": history, "weights": list(lambdas(strategy))}
        if strategy in RESULT_NAMES:
            write_csv(per_image_path(RESULT_NAMES[strategy]), per_img)
            samples[f"fake_{strategy}"] = to_uint8(gen[:N_SAMPLES])
            conditionality["models"][strategy] = _conditionality(p, m, snaps, dataset, obj, x_val, y_val, x_val_tilde)
    for strategy, name in RESULT_NAMES.items():
        last = conditionality["models"][strategy]["lengths"][-1]
        write_csv(per_image_path(f"conditionality_{'baseline' if strategy == BASELINE else 'acontrario'}"),
                  [{"item": i, "judged_real": int(v)} for i, v in enumerate(last["optimal"]["real_acontrario_items"])])
        for length in conditionality["models"][strategy]["lengths"]:
            for which in ("trained", "optimal"):
                length[which].pop("real_acontrario_items")
    write_npz(samples_path("label2image"), samples)
    write_json(metrics_path("label2image"), result)
    write_json(metrics_path("conditionality"), conditionality)
    return {"label2image": result, "conditionality": conditionality}


def _conditionality(p: Params, m: PairedCGAN, snaps, dataset, obj, x_val, y_val, x_val_tilde) -> dict:
    c = p.ch3.label2image
    out = {"lengths": []}
    for snap in snaps:
        fresh = build_pix2pix(p, 0)
        G, D = fresh.G, fresh.D
        G.load_state_dict(snap.G), D.load_state_dict(snap.D)
        device = next(m.parameters()).device
        G.to(device), D.to(device)
        entry = {"step": snap.step}
        opt_D, losses = optimal_discriminator(G, D, dataset, obj, c.optimal_steps, c.optimal_lr, c.train.batch_size,
                                              seed=p.ch3.seed + snap.step, beta1=p.ch3.gan.beta1)
        for which, disc in (("trained", D), ("optimal", opt_D)):
            sc = pairing_scores(G, disc, x_val, y_val, x_val_tilde)
            summary = decision_summary(sc)
            entry[which] = {"summary": summary, "histogram": histogram(sc),
                            "real_acontrario_items": ((sc["real_acontrario"] > 0).mean(1) > 0.5).astype(int).tolist(),
                            "share_real_acontrario_rejected": 1 - summary["real_acontrario"]["patches_judged_real"],
                            "separation": separation(sc)}
        entry["optimal_loss"] = losses
        out["lengths"].append(entry)
    return out
