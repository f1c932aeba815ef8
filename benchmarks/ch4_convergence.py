"""How fast the chapter-4 baseline converges: AbsRel against training steps.

Self-supervision from random weights is slow to start, and the ``cpu`` preset has to train many
depth models, so its configuration is chosen from this measurement: each configuration below
trains the Monodepth2-style model (``depthcast.experiments.ch4``) for ``steps`` steps (800 unless said otherwise) and logs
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
BASE = dict(height=64, width=192, encoder="resnet18", lr=1e-4, precision="bf16", init="crops", steps=800,
            lr_decay_at=0.75, automask_warmup=100, seed=0)
# name -> changes to BASE (the cpu preset's configuration). init "crops": both encoders start from
# `python -m depthcast pretrain` (classification of the synthetic object crops, no depth).
CONFIGS = {
    # the auto-mask from step 0 (the thesis's objective throughout): the pose network settles on a
    # wrong motion and the depth on a template (experiments/ch4.make_loss_fn)
    "r18_64x192_bf16_lr1e-4_crops_nowarmup_400": dict(automask_warmup=0, steps=400),
    # a faster learning rate (5e-4 saturated every depth sigmoid within 30 warm-up steps)
    "r18_64x192_bf16_lr2e-4_crops": dict(lr=2e-4),
    # the cpu preset's configuration with another seed (decoder init, batch order, augmentation):
    # does it reliably pass the constant?
    "r18_64x192_bf16_lr1e-4_crops_seed1": dict(seed=1),
}
# The cpu preset's own training (stage train_ch4_monodepth2) logs the same validation: its curve
# is collected too, under this name (it is not retrained here): BASE today.
CPU_PRESET_RUN = ("cpu_preset_monodepth2", Path("runs/ch4/monodepth2"))


def settings(name: str) -> dict:
    return {**BASE, **CONFIGS[name]}


def configured(name: str):
    c = settings(name)
    params = preset("cpu")
    params = params.model_copy(update=dict(seed=c["seed"], data=params.data.model_copy(
        update=dict(height=c["height"], width=c["width"]))))
    ch = params.ch4
    weights = str(encoder_weights_path(c["encoder"])) if c["init"] == "crops" else None
    cfg = ch.model_copy(update=dict(
        precision=c["precision"], lr_decay_at=c["lr_decay_at"], automask_warmup=c["automask_warmup"],
        model=ch.model.model_copy(update=dict(encoder=c["encoder"], pose_encoder=c["encoder"],
                                              encoder_weights=weights, pose_weights=weights)),
        train=ch.train.model_copy(update=dict(max_steps=c["steps"], lr=c["lr"], log_every=25,
                                              checkpoint_every=100))))
    return params, cfg


def _tsv(path: Path) -> list[tuple[int, float]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return [(int(r["step"]), float(r[path.stem])) for r in csv.DictReader(f, delimiter="\t")]


def collect(name: str, run: Path | None = None, config: dict | None = None) -> dict | None:
    run = run or RUNS / name
    if not (run / ch4.WEIGHTS_NAME).is_file():
        return None
    metrics = run / "dvclive" / "plots" / "metrics"
    out = {**(config or settings(name)),
           "loss": _tsv(metrics / "train" / "loss.tsv"),
           "samples_per_s": _tsv(metrics / "train" / "samples_per_s.tsv")}
    for m in ("abs_rel", "rmse", "a1"):
        out[f"val_{m}"] = _tsv(metrics / "val" / f"{m}.tsv")
    timing = run / "wall_seconds.txt"
    out["wall_s"] = float(timing.read_text()) if timing.is_file() else None
    return out


def cpu_preset_settings() -> dict:
    p = preset("cpu")
    c = p.ch4
    return dict(height=p.data.height, width=p.data.width, encoder=c.model.encoder, lr=c.train.lr,
                precision=c.precision, init="crops" if c.model.encoder_weights else "scratch",
                steps=c.train.max_steps, lr_decay_at=c.lr_decay_at, automask_warmup=c.automask_warmup, seed=p.seed)


def run(cfg, timeit) -> dict:
    only = os.environ.get("DEPTHCAST_CONVERGENCE_ONLY")
    for name in CONFIGS:
        if only and name != only:
            continue
        params, c = configured(name)
        run_dir = RUNS / name
        if not (run_dir / ch4.WEIGHTS_NAME).is_file():
            start = time.perf_counter()
            ch4.train(params, cfg=c, run_dir=run_dir, validate_every=100)
            (run_dir / "wall_seconds.txt").write_text(f"{time.perf_counter() - start:.1f}\n")
    # the constant on the same frames (the GT does not depend on the network's input size)
    reference = ch4.TrainValidation(configured(next(iter(CONFIGS)))[0]).constant_reference()
    results = {name: collect(name) for name in CONFIGS}
    name, run = CPU_PRESET_RUN
    results[name] = collect(name, run, cpu_preset_settings())
    return {"validation": "48 frames of the training drives, dense synthetic GT, Garg crop, "
                                          "median scaling",
            "constant_reference": reference, "configs": {k: v for k, v in results.items() if v is not None}}
