"""How fast the chapter-4 baseline converges from scratch: AbsRel against training steps.

Self-supervision from random weights is slow to start, and the ``cpu`` preset has to train many
depth models, so its configuration is chosen from this measurement: each configuration below
trains the Monodepth2-style model (``depthcast.experiments.ch4``) for ``STEPS`` steps and logs
AbsRel / RMSE / delta<1.25 every 100 steps (dvclive ``val/*``) on 48 frames of the *training*
drives with their dense synthetic GT (the loss never sees depth; the test split stays unused),
next to the same frames scored for a median-scaled constant map (each image's GT median).

Run all: ``python -m depthcast bench ch4_convergence`` (about 15 min per configuration on one
thread of this machine; finished runs under ``runs/bench/ch4_convergence/`` are reused, so it
resumes). ``DEPTHCAST_CONVERGENCE_ONLY=name`` trains one configuration only (to run two
processes side by side); the JSON always collects every finished run. Wall times depend on the
load of the machine: compare steps, and time only within one run.
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

from depthcast.config import preset
from depthcast.experiments import ch4
from depthcast.experiments.pretrain import encoder_weights_path

RUNS = Path("runs/bench/ch4_convergence")
STEPS = 800
# name -> (height, width, encoder, lr, precision, initialisation); "crops": the encoders start from
# `python -m depthcast pretrain` (classification of the synthetic object crops, no depth)
CONFIGS = {
    "r18_64x192_bf16_lr5e-4": (64, 192, "resnet18", 5e-4, "bf16", "scratch"),
    "r18_64x192_bf16_lr5e-4_crops": (64, 192, "resnet18", 5e-4, "bf16", "crops"),
    "r18_64x192_bf16_lr1e-4": (64, 192, "resnet18", 1e-4, "bf16", "scratch"),
    "r18_64x192_fp32_lr5e-4": (64, 192, "resnet18", 5e-4, "fp32", "scratch"),
    "r18_96x320_bf16_lr5e-4": (96, 320, "resnet18", 5e-4, "bf16", "scratch"),
}


def configured(name: str):
    H, W, encoder, lr, precision, init = CONFIGS[name]
    params = preset("cpu")
    params = params.model_copy(update=dict(data=params.data.model_copy(update=dict(height=H, width=W))))
    c = params.ch4
    cfg = c.model_copy(update=dict(
        precision=precision, model=c.model.model_copy(update=dict(
            encoder=encoder, pose_encoder=encoder,
            encoder_weights=str(encoder_weights_path(encoder)) if init == "crops" else None,
            pose_weights=str(encoder_weights_path(encoder)) if init == "crops" else None)),
        train=c.train.model_copy(update=dict(max_steps=STEPS, lr=lr, log_every=25, checkpoint_every=100))))
    return params, cfg


def _tsv(path: Path) -> list[tuple[int, float]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return [(int(r["step"]), float(r[path.stem])) for r in csv.DictReader(f, delimiter="\t")]


def collect(name: str) -> dict | None:
    run = RUNS / name
    if not (run / ch4.WEIGHTS_NAME).is_file():
        return None
    metrics = run / "dvclive" / "plots" / "metrics"
    H, W, encoder, lr, precision, init = CONFIGS[name]
    out = {"height": H, "width": W, "encoder": encoder, "lr": lr, "precision": precision, "init": init,
           "steps": STEPS,
           "loss": _tsv(metrics / "train" / "loss.tsv"),
           "samples_per_s": _tsv(metrics / "train" / "samples_per_s.tsv")}
    for m in ("abs_rel", "rmse", "a1"):
        out[f"val_{m}"] = _tsv(metrics / "val" / f"{m}.tsv")
    timing = run / "wall_seconds.txt"
    out["wall_s"] = float(timing.read_text()) if timing.is_file() else None
    return out


def run(cfg, timeit) -> dict:
    only = os.environ.get("DEPTHCAST_CONVERGENCE_ONLY")
    reference = None
    for name in CONFIGS:
        if only and name != only:
            continue
        params, c = configured(name)
        run_dir = RUNS / name
        if not (run_dir / ch4.WEIGHTS_NAME).is_file():
            start = time.perf_counter()
            ch4.train(params, cfg=c, run_dir=run_dir, validate_every=100)
            (run_dir / "wall_seconds.txt").write_text(f"{time.perf_counter() - start:.1f}\n")
        if reference is None:
            reference = ch4.TrainValidation(params).constant_reference()
    results = {name: collect(name) for name in CONFIGS}
    return {"steps": STEPS, "validation": "48 frames of the training drives, dense synthetic GT, Garg crop, "
                                          "median scaling",
            "constant_reference": reference, "configs": {k: v for k, v in results.items() if v is not None}}
