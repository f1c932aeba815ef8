"""Levers of the self-supervised objective at the chapter-4 baseline (issue 14's AbsRel bar).

``ch4_depth_bounds`` found that the baseline's network reaches AbsRel 0.124 when supervised by
the true depth, 0.210 self-supervised with the true poses, 0.250 as trained: the objective, not
the network, holds it back. At 64 x 192 a frame-to-frame baseline of about a metre moves a
point 20 m away by about a pixel, and a 20 % depth error moves its warp by under half a pixel,
so the photometric error barely tells depths apart. The arms change one thing each:

- **wider source offsets**: the sources t - 2 and t + 2 instead of t - 1 and t + 1 (the parallax
  doubles; so do occlusions and the share of points leaving the view);
- **the loss at the render size**: the networks still see 64 x 192 frames, but the photometric
  error is taken between 96 x 320 frames (the synthetic KITTI's render size in the ``cpu``
  preset) with every depth scale upsampled to it, as Monodepth2 upsamples to its input size;
- **the networks at the render size** (96 x 320 in, loss and evaluation input alike), with 400
  steps: about the baseline's wall time (the issue's "resolution at equal wall time");
- **three times the steps** (3000, the same schedule shape: lr x 0.1 after 75 %), the training
  curve on the training drives' validation frames showing how far longer training goes;
- **the thesis's learning rate**, 1e-4 (the preset's 2e-4; the same schedule);
- **a shallower or a narrower network at equal wall time**: ResNet-10-T depth and pose encoders
  (one basic block per stage instead of ResNet-18's two), or ResNet-18's with half the channels
  in every stage; the decoder follows the encoder's channels; each with the steps that fit in the
  baseline's minutes;
- **the learning-rate schedule's shape**: a linear warm-up over the first 5 % of the steps (from
  a tenth of the lr) and a cosine decay to zero, instead of the preset's (and Monodepth2's)
  constant lr with one x0.1 drop at 75 %; the same lr and steps;
- **128 x 416 at equal wall time**: the issue's third resolution, above the ``cpu`` render's
  96 x 320, so the arm renders the same synthetic KITTI world at 128 x 416 (same seed and
  drives; under ``runs/bench/ch4_objective_levers/data/``) and trains, evaluates and scores on
  it. Its steps are the baseline's 1000 scaled by the ratio of the two training steps' median
  times, measured here before it trains (the test GT is that render's LiDAR, projected at
  128 x 416: the same scans, so the same points up to the image border).

Part 1 (no training) is ``ch4_depth_bounds``'s objective check at each offset and size: the
photometric error of the true depth against the image-independent "farther with height" prior,
both warped with the true poses. Part 2 trains the baseline as its stage does (same network,
initialisation, seed, threads, batch, lr, schedule, augmentation, auto-mask warm-up, validation
every checkpoint; the pose network's poses) with one lever changed, and scores it with the
pipeline's evaluation. The arm ``baseline`` is the stage's training itself, rerun here, so that
every comparison is between runs on the same host and rendered data.

Run: ``python -m depthcast bench ch4_objective_levers`` on the ``cpu`` params.yaml after
``dvc repro prepare_kitti`` (about 13 minutes per 1000 steps at 64 x 192 on two threads, two
hours in all). Runs live under ``runs/bench/ch4_objective_levers/<arm>/`` and are reused when
their weights exist (``bench_minutes.json`` beside them keeps the measured training minutes);
``DEPTHCAST_LEVERS_ONLY=name[,name...]`` runs those arms and keeps the other rows as recorded
(each new row records the machine it ran on).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import NamedTuple

import timm
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from depthcast.bench import load_module, machine, make_timer, selected_arms
from depthcast.config import load_params
from depthcast.data.synth.datasets import render
from depthcast.data.kitti_frames import TRAIN_SPLIT, split_index
from depthcast.data.sequences import CH4, SnippetSpec
from depthcast.depthkit.common import Objective, family_loss
from depthcast.experiments import ch4
from depthcast.losses.reprojection import ObjectiveOptions


bounds = load_module(Path(__file__).with_name("ch4_depth_bounds.py"))
train_step = load_module(Path(__file__).with_name("ch4_train_step.py"))

RUNS = Path("runs/bench/ch4_objective_levers")
RECORDED = Path("results/bench/ch4_objective_levers.json")
RENDERED = "bench_render.json"   # written last into an arm's render: the render is complete
CHECK_OFFSETS = (1, 2, 3)


# A training step with ResNet-10-T encoders took 0.69x one with ResNet-18's here, one with half-width
# ResNet-18 encoders 0.56x (batch 4, 64 x 192, two threads, 2026-12-24: medians 0.42 and 0.34 s
# against 0.61 s), so the baseline's 1000 steps' minutes hold about 1440 and 1800 of theirs
RESNET10T_STEPS = 1440
HALF_WIDTH_STEPS = 1800
HALF_WIDTH_RESNET18 = "resnet18_half_width"


def _register_half_width_resnet18() -> None:
    """timm's ResNet-18 with half the channels in every stage (32-64-128-256; the 64-channel stem kept),
    registered under ``HALF_WIDTH_RESNET18`` so that the kit's ``Encoder`` builds it by name."""
    if HALF_WIDTH_RESNET18 in timm.list_models():
        return

    def resnet18_half_width(pretrained: bool = False, **kwargs):
        return timm.models.resnet.resnet18(pretrained=False, channels=(32, 64, 128, 256), **kwargs)

    # timm files an entrypoint under its module, which must be imported; the bench runner loads this
    # file outside sys.modules, so it goes beside ResNet-18 in timm's resnet module (this process only)
    resnet18_half_width.__module__ = timm.models.resnet.__name__
    timm.models.register_model(resnet18_half_width)


class Arm(NamedTuple):   # (not a dataclass: the bench runner loads this file outside sys.modules)
    """One change to the baseline's training (``None``: as the stage trains)."""

    doc: str
    sources: tuple[int, ...] = (-1, 1)          # source offsets of the target t
    loss_size: tuple[int, int] | None = None     # (H, W) of the photometric loss (default: the network size)
    net_size: tuple[int, int] | None = None      # (H, W) of the networks, the loss and the evaluation's input
    steps: int | None = None
    encoder: str | None = None                   # timm name of the depth and pose encoders (default: the preset's)
    lr: float | None = None
    render_size: tuple[int, int] | None = None   # (H, W) of the arm's own synthetic KITTI render (default: the stage's)
    equal_time: bool = False                     # steps: the baseline's, times its step time over this arm's (measured)
    cosine: bool = False                         # warm-up + cosine decay instead of the preset's x0.1 step at 75 %


ARMS = {
    "baseline": Arm("the stage's training, rerun here"),
    "offsets_2": Arm("sources t-2 and t+2", sources=(-2, 2)),
    "loss_96x320": Arm("the photometric loss at the render size, the networks at 64 x 192", loss_size=(96, 320)),
    "net_96x320_400": Arm("the networks at the render size, 400 steps (about the baseline's minutes)",
                          net_size=(96, 320), steps=400),
    "steps_3000": Arm("three times the steps (same schedule shape: lr x0.1 at 75 %)", steps=3000),
    "lr_1e-4": Arm("the thesis's (and Monodepth2's) learning rate 1e-4 instead of the preset's 2e-4", lr=1e-4),
    "resnet18_half_width_equal_time": Arm("ResNet-18 depth and pose encoders with half the channels in every stage, "
                                          "as many steps as fit in the baseline's minutes",
                                          encoder=HALF_WIDTH_RESNET18, steps=HALF_WIDTH_STEPS),
    "resnet10t_equal_time": Arm("ResNet-10-T depth and pose encoders (one block per stage instead of two), "
                                "as many steps as fit in the baseline's minutes", encoder="resnet10t", steps=RESNET10T_STEPS),
    "cosine_schedule": Arm("linear warm-up over 5 % of the steps, then cosine decay to 0, instead of the x0.1 step "
                           "at 75 %", cosine=True),
    "net_128x416_equal_time": Arm("the world rendered at 128 x 416 and the networks at that size, as many steps as "
                                  "fit in the baseline's minutes", net_size=(128, 416), render_size=(128, 416),
                                  equal_time=True),
}


class NetworkSizeInputs(Dataset):
    """Snippets loaded at the loss size whose network inputs (``image_aug``) are area-resized to the
    network size: the loss sees ``image`` and ``K`` at the loss size, the depth and pose networks
    the same frames as the baseline's (up to the resize order)."""

    def __init__(self, base, size: tuple[int, int]):
        self.base, self.size = base, size

    def __len__(self) -> int:
        return len(self.base)

    def set_epoch(self, epoch: int) -> None:
        self.base.set_epoch(epoch)

    def __getitem__(self, i: int) -> dict:
        sample = dict(self.base[i])
        sample["image_aug"] = F.interpolate(sample["image_aug"], size=self.size, mode="area")
        return sample


def _sized(params, size: tuple[int, int]):
    return params.model_copy(update={"data": params.data.model_copy(update={"height": size[0], "width": size[1]})})


def _val_curve(run_dir: Path) -> list[list[float]]:
    """(step, AbsRel) of the training-drive validation that ``fit`` logged (dvclive)."""
    path = run_dir / "dvclive/plots/metrics/val/abs_rel.tsv"
    if not path.is_file():
        return []
    rows = [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]
    return [[int(step), round(float(value), 4)] for step, value in rows]


def rendered_kitti(params, size: tuple[int, int]):
    """``params`` reading a synthetic KITTI rendered at ``size`` (same world seed and drives as the
    stage's), rendered once under ``RUNS / "data"`` and reused when complete."""
    h, w = size
    root = RUNS / "data" / f"kitti_{h}x{w}"
    cfg = params.synth.kitti.model_copy(update=dict(height=h, width=w))
    done = root / RENDERED
    if not done.is_file():
        start = time.perf_counter()
        render("kitti", cfg, root, params.synth.seed, params.synth.workers)
        done.write_text(json.dumps({"config": cfg.model_dump(), "seed": params.synth.seed,
                                    "minutes": round((time.perf_counter() - start) / 60, 2)}))
    return params.model_copy(update={"data": params.data.model_copy(update={"kitti_root": str(root)})})


def step_seconds(params, size: tuple[int, int], repeats: int = 5) -> float:
    """Median seconds of one training step of the baseline (batch, precision and threads of the
    preset) at network size ``size``, on a fixed synthetic batch (``ch4_train_step``'s)."""
    cfg = params.ch4
    batch = train_step.synthetic_batch(cfg.train.batch_size, *size)
    torch.set_num_threads(params.runtime.threads)
    _, _, step = train_step.model_and_step(cfg, batch, cfg.precision)
    return make_timer(repeats)(step)["median_s"]


WARMUP_SHARE = 0.05


def cosine_schedule(max_steps: int):
    """Linear warm-up from lr/10 over ``WARMUP_SHARE`` of the steps, then cosine annealing to 0
    (stepped once per training step, as ``fit`` steps every scheduler)."""
    warmup = max(1, round(WARMUP_SHARE * max_steps))
    sched = torch.optim.lr_scheduler

    def factory(optimizer):
        return sched.SequentialLR(optimizer, [sched.LinearLR(optimizer, start_factor=0.1, total_iters=warmup),
                                              sched.CosineAnnealingLR(optimizer, T_max=max_steps - warmup)],
                                  milestones=[warmup])
    return factory


def train_arm(params, name: str, arm: Arm) -> dict:
    step_medians = {}
    steps = arm.steps
    if arm.equal_time:   # measured before any training, on the same (idle) machine
        step_medians = {"baseline": round(step_seconds(params, (params.data.height, params.data.width)), 3),
                        "arm": round(step_seconds(params, arm.net_size), 3)}
        steps = round(params.ch4.train.max_steps * step_medians["baseline"] / step_medians["arm"])
    if arm.render_size is not None:
        params = rendered_kitti(params, arm.render_size)
    if arm.net_size is not None:
        params = _sized(params, arm.net_size)
    cfg = params.ch4
    train = cfg.train.model_copy(update={k: v for k, v in (("max_steps", steps), ("lr", arm.lr)) if v})
    model_cfg = cfg.model.model_copy(update=dict(encoder=arm.encoder, pose_encoder=arm.encoder) if arm.encoder else {})
    cfg = cfg.model_copy(update={"train": train, "model": model_cfg})
    spec = SnippetSpec(f"ch4_{name}", inputs=(0,), targets=(0,), sources={0: arm.sources})
    torch.set_num_threads(params.runtime.threads)
    torch.manual_seed(params.seed)
    model = ch4.build_model(cfg)
    if arm.loss_size is None:
        dataset = ch4.training_set(params, cfg, spec)
    else:
        dataset = NetworkSizeInputs(ch4.training_set(_sized(params, arm.loss_size), cfg, spec),
                                    (params.data.height, params.data.width))
    loss = family_loss(model, Objective(spec, ObjectiveOptions.from_config(cfg.loss), cfg.precision,
                                        cfg.automask_warmup))
    run_dir = RUNS / name
    minutes = bounds._train(model, loss, dataset, cfg, run_dir, params.seed, runtime=params.runtime,
                            on_step_start=loss.at_step,
                            scheduler_factory=cosine_schedule(train.max_steps) if arm.cosine else bounds._schedule(cfg),
                            validate=ch4.TrainValidation(params),
                            validate_every=cfg.train.checkpoint_every)
    timing = json.loads((run_dir / "bench_minutes.json").read_text())
    return {"doc": arm.doc, "sources": list(arm.sources),
            "net_size": [params.data.height, params.data.width],
            "loss_size": list(arm.loss_size or (params.data.height, params.data.width)),
            "steps": train.max_steps, "lr": train.lr, "schedule": "warm-up + cosine" if arm.cosine else "x0.1 at 75 %",
            "encoder": cfg.model.encoder, "snippets": len(dataset), "train_minutes": minutes,
            "s_per_step": round(60 * minutes / train.max_steps, 3), "timing_note": timing.get("note", ""),
            **({"equal_time_step_medians_s": step_medians} if step_medians else {}),
            "machine": machine(), "val_abs_rel": _val_curve(run_dir), **bounds._scores(model, run_dir, params, name)}


def objective_checks(params) -> dict:
    out = {}
    for h, w in ((params.data.height, params.data.width), (params.synth.kitti.height, params.synth.kitti.width)):
        frames = bounds.FramesWithDepth(params.data.root("kitti"), h, w)
        index = split_index(frames, TRAIN_SPLIT, CH4)
        for n in CHECK_OFFSETS:
            out[f"{h}x{w}/t±{n}"] = bounds.objective_check(params, frames, index, offset=n)
    return out


def run(cfg, timeit) -> dict:
    _register_half_width_resnet18()
    params = load_params("params.yaml")
    if params.preset != "cpu":
        raise SystemExit(f"ch4_objective_levers: run it on the cpu preset (params.yaml is {params.preset!r})")
    committed = Path("results/ch4/metrics/monodepth2.json")
    start = time.perf_counter()
    checks = objective_checks(params)
    check_minutes = round((time.perf_counter() - start) / 60, 2)
    to_run, kept = selected_arms("DEPTHCAST_LEVERS_ONLY", ARMS, RECORDED)
    rows = {**kept, **{name: train_arm(params, name, ARMS[name]) for name in to_run}}
    return {
        "objective_check": checks,
        "objective_check_minutes": check_minutes,
        "arms": {name: rows[name] for name in ARMS if name in rows},   # in ARMS's order
        "committed_baseline_abs_rel": json.loads(committed.read_text())["all"]["abs_rel"] if committed.is_file()
        else math.nan,
        "bar_abs_rel": 0.15,
    }
