"""Two bounds on what chapter 4's baseline can learn from the synthetic world (issue 14's AbsRel bar).

The committed baseline stops at AbsRel 0.250 against the bar's 0.15, and its depth maps look like
a blurred "farther with height" prior. Two questions separate the possible causes:

1. **Does the objective prefer the true depth?** (no training) On training snippets (frames t-1,
   t, t+1 of ``data.sequences.CH4``), each source is warped into the target with the renderer's
   *true* relative pose (``synth_gt`` camera poses) and one of these depth maps, and the
   photometric error of eq:ssim is taken per pixel, the minimum over the two sources (the
   objective's min-reprojection), on static pixels only (moving objects break the rigid warp
   whatever the depth):

   - ``true``: the renderer's dense depth at the network size;
   - ``true_blurred``: the same with its disparity box-filtered over 15 x 15 pixels (edges lost,
     layout kept);
   - ``prior``: the per-pixel median of the true depth over the training frames, i.e. the best
     image-independent map, the "farther with height" layout;
   - ``constant``: the median true depth everywhere;
   - ``identity``: the unwarped sources (what the auto-mask compares with).

   The gap between ``true`` and ``prior`` is the signal that pulls a network away from the prior;
   the share of pixels where the true depth warps better says how much of the image carries it.

2. **Can the network and resolution reach the bar at all?** The baseline's depth network
   (encoder and decoder of the ``cpu`` preset, same initialisation, seed, steps, batch, lr and
   schedule) trained on the true dense depth with the scale-invariant log loss (Eigen et al. 2014,
   lambda = 1, every decoder scale at full resolution), then scored by the pipeline's own
   evaluation (LiDAR GT, Garg crop, per-image median scaling). Supervised training bounds what
   any self-supervised objective can give this network in these steps.

3. **Is it the pose network?** The baseline trained as its stage trains it (the self-supervised
   objective, its options and auto-mask warm-up, same steps), but every source warped with the
   *true* relative pose (translation divided by the baseline's own ~455 m depth unit) instead of
   the pose network's. Between 1 and 2 it tells how much of the gap the ego-motion estimate costs.

Run: ``python -m depthcast bench ch4_depth_bounds`` on the ``cpu`` params.yaml after
``dvc repro prepare_kitti`` (about 20 minutes on two threads). The supervised run lives under
``runs/bench/ch4_depth_bounds/si<lambda>/`` and is reused when its weights exist.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from depthcast.config import load_params
from depthcast.data.formats import synth_gt
from depthcast.data.kitti_frames import TRAIN_SPLIT, KittiFrames, parse_sequence, split_index
from depthcast.data.sequences import CH4, SnippetAugment, SnippetDataset
from depthcast.depthkit.common import unwrap
from depthcast.depthkit.validation import depth_predictor
from depthcast.evaluation.depth import evaluate
from depthcast.experiments import ch4
from depthcast.geometry import inverse_warp
from depthcast.losses.photometric import photometric_error
from depthcast.losses.reprojection import ObjectiveOptions, self_supervised_loss
from depthcast.models.registry import DepthModel
from depthcast.training import WEIGHTS_NAME, fit

RUNS = Path("runs/bench/ch4_depth_bounds")
N_SNIPPETS = 192            # evenly spaced over the training snippets (objective check)
BLUR = 15                   # box filter side of true_blurred (pixels at the network size)
# the scale-invariant log loss var(log D - log D*) (Eigen et al. 2014 with lambda = 1): the network's
# depth has its own units, as the self-supervised one's (about 455 m per unit at the cpu preset's
# 0.01 floor), and a metric target (lambda < 1) would push its sigmoids into saturation (20 m is
# sigma = 0.0004): a first run with lambda = 0.85 stayed at the median-scaled constant's AbsRel
SI_LAMBDA = 1.0
MAX_GT_DEPTH = 80.0         # depth beyond (and the sky, stored as 0) is left out of losses and checks


class FramesWithDepth(KittiFrames):
    """KITTI frames plus the renderer's truth for the same camera: ``depth``, its dense depth at the
    network size, and ``pose``, ``T_world_cam`` (4x4; the right camera's from the left's and the rig)."""

    def __call__(self, sequence: str, frame: int) -> dict:
        out = super().__call__(sequence, frame)
        folder, cam = parse_sequence(sequence)
        depth = synth_gt.read_dense_depth(self.drive(folder).path, frame, cam)
        out["depth"] = cv2.resize(depth, (self.width, self.height), interpolation=cv2.INTER_NEAREST)
        out["pose"] = self._poses(sequence)[frame]
        return out

    @functools.cache
    def _poses(self, sequence: str) -> np.ndarray:
        """``T_world_cam`` of every frame of ``sequence`` (float32, row = frame id), read once."""
        folder, cam = parse_sequence(sequence)
        drive = self.drive(folder)
        poses = synth_gt.read_camera_poses(drive.path)   # (N, 4, 4) T_world_cam2
        if len(poses) != len(self.frames(sequence)):
            raise ValueError(f"{sequence}: {len(poses)} poses for {len(self.frames(sequence))} frames")
        cam2_from_cam = np.eye(4)
        cam2_from_cam[:3, 3] = drive.calib.offset(2) - drive.calib.offset(cam)   # rectified rig: a translation
        return (poses @ cam2_from_cam).astype(np.float32)


def _dynamic(frames: KittiFrames, sequence: str, frame: int) -> np.ndarray | None:
    folder, cam = parse_sequence(sequence)
    if cam != 2:   # the renderer stores the dynamic mask of the left camera only
        return None
    mask = synth_gt.read_dynamic(frames.drive(folder).path, frame)
    return cv2.resize(mask, (frames.width, frames.height), interpolation=cv2.INTER_NEAREST).astype(bool)


def _relative_poses(views: list[dict]) -> torch.Tensor:
    """``T_source_target`` (2, 4, 4) of frames t-n and t+n (``views``: t-n, t, t+n) from the true poses."""
    target = views[1]["pose"].astype(np.float64)
    return torch.tensor(np.stack([np.linalg.inv(v["pose"].astype(np.float64)) @ target for v in (views[0], views[2])]),
                        dtype=torch.float32)


def objective_check(params, frames: KittiFrames, index: list[tuple[str, int]], offset: int = 1) -> dict:
    """Part 1: the per-pixel photometric error of each depth map, warped with the true poses from
    the sources t - ``offset`` and t + ``offset``, at the size of ``frames``."""
    available = {s: set(frames.frames(s)) for s in {s for s, _ in index}}   # each drive's frame ids, read once
    left = [(s, f) for s, f in index if parse_sequence(s)[1] == 2 and {f - offset, f + offset} <= available[s]]
    chosen = [left[i] for i in np.linspace(0, len(left) - 1, min(N_SNIPPETS, len(left))).round().astype(int)]
    items = [(seq, f, [frames(seq, f + o) for o in (-offset, 0, offset)]) for seq, f in chosen]
    # the prior: the per-pixel median over every training frame's true depth (sky left out)
    stack = np.stack([frames(s, f)["depth"] for s, f in left[:: max(1, len(left) // 400)]]).astype(np.float64)
    stack[(stack <= 0) | (stack > MAX_GT_DEPTH)] = np.nan
    prior = np.nan_to_num(np.nanmedian(stack, axis=0), nan=MAX_GT_DEPTH).astype(np.float32)
    errors = {k: [] for k in ("true", "true_blurred", "prior", "constant", "identity")}
    wins = {k: [] for k in ("true_blurred", "prior", "constant")}
    for seq, f, views in items:
        depth = views[1]["depth"]
        valid = (depth > 0) & (depth <= MAX_GT_DEPTH)
        dyn = _dynamic(frames, seq, f)
        keep = valid & ~dyn if dyn is not None else valid
        keep_t = torch.from_numpy(keep)
        disp = np.where(valid, 1.0 / np.maximum(depth, 1e-3), 1.0 / MAX_GT_DEPTH).astype(np.float32)
        blurred = 1.0 / np.maximum(cv2.blur(disp, (BLUR, BLUR)), 1e-6)
        const = np.full_like(depth, float(np.median(depth[valid])))
        maps = {"true": np.where(valid, depth, MAX_GT_DEPTH), "true_blurred": blurred, "prior": prior,
                "constant": const}
        K = torch.from_numpy(views[1]["K"]).float()
        img = [torch.from_numpy(v["image"]).permute(2, 0, 1).float().div(255.0)[None] for v in views]
        target, sources = img[1], torch.cat([img[0], img[2]])
        T = _relative_poses(views)
        per_map = {}
        for name, d in maps.items():
            dt = torch.from_numpy(np.ascontiguousarray(d, dtype=np.float32))[None, None].expand(2, 1, -1, -1)
            warped, _ = inverse_warp(sources, dt, T, K.expand(2, 3, 3), padding="border")
            per_map[name] = photometric_error(target.expand(2, -1, -1, -1), warped).min(0).values[0]
        per_map["identity"] = photometric_error(target.expand(2, -1, -1, -1), sources).min(0).values[0]
        for name, err in per_map.items():
            errors[name].append(err[keep_t].mean().item())
        for name in wins:
            wins[name].append((per_map["true"][keep_t] < per_map[name][keep_t]).float().mean().item())
    return {
        "snippets": len(items),
        "mean_error_static": {k: float(np.mean(v)) for k, v in errors.items()},
        "share_of_pixels_where_true_warps_better_than": {k: float(np.mean(v)) for k, v in wins.items()},
        "true_over_prior_error_ratio": float(np.mean(errors["true"]) / np.mean(errors["prior"])),
    }


def supervised_loss(model, batch):
    """Scale-invariant log loss of every decoder scale (upsampled), averaged, against the true depth of frame t."""
    net, t = unwrap(model), CH4.position(0)
    image = batch.get("image_aug", batch["image"])[:, t]
    gt = batch["depth"][:, t].float()
    valid = (gt > 0) & (gt <= MAX_GT_DEPTH)
    terms = []
    for sigma in net.depth_outputs(image):
        sigma = F.interpolate(sigma, size=gt.shape[-2:], mode="bilinear", align_corners=False)
        d = (torch.log(net.to_depth(sigma)) - torch.log(gt.clamp(min=1e-3)))[valid]
        terms.append(d.pow(2).mean() - SI_LAMBDA * d.mean().pow(2))
    loss = sum(terms) / len(terms)
    return loss, {"si_log": loss.detach()}


def _as_the_baseline(params):
    """The baseline stage's threads, seed, initial network and training snippets (with the truth added)."""
    cfg = params.ch4
    torch.set_num_threads(params.runtime.threads)
    torch.manual_seed(params.seed)
    model = ch4.build_model(cfg)
    frames = FramesWithDepth(params.data.root("kitti"), params.data.height, params.data.width)
    index = split_index(frames, TRAIN_SPLIT, CH4)
    dataset = SnippetDataset(index, CH4, frames, augment=SnippetAugment() if cfg.augment else None, seed=params.seed)
    return cfg, model, dataset


def supervised_bound(params) -> dict:
    """Part 2: the baseline's depth network trained on the true depth, scored by the pipeline's evaluation."""
    cfg, model, dataset = _as_the_baseline(params)
    run_dir = RUNS / f"si{SI_LAMBDA:g}"
    minutes = _train(model, supervised_loss, dataset, cfg, run_dir, params.seed, runtime=params.runtime,
                     scheduler_factory=_schedule(cfg))
    return {"loss": f"mean(d^2) - {SI_LAMBDA:g} mean(d)^2, d = log D - log D_true, every scale",
            "steps": cfg.train.max_steps, "batch_size": cfg.train.batch_size, "train_minutes": minutes,
            **_scores(model, run_dir, params, "supervised_bound")}


# the baseline's own depth unit (config.py, the 0.01 floor: about 455 m per network unit): the true
# translations are divided by it so that the depth head works where the baseline's does, not in
# its sigmoid's saturated tail
BASELINE_METRES_PER_UNIT = 455.0


class TruePoseLoss:
    """The baseline's objective (its options and auto-mask warm-up), the sources warped with the
    true relative poses instead of the pose network's."""

    def __init__(self, cfg):
        self.options = ObjectiveOptions.from_config(cfg.loss)
        self.warmup, self.step = cfg.automask_warmup, 0
        (target,) = CH4.targets
        self.t, self.sources = CH4.position(target), [CH4.position(o) for o in CH4.sources[target]]

    def at_step(self, step: int) -> None:
        self.step = step

    def __call__(self, model, batch):
        net = unwrap(model)
        images = batch["image"]
        aug = batch.get("image_aug", images)
        disps = [d.float() for d in net.depth_outputs(aug[:, self.t])]
        pose = batch["pose"].double()   # (B, F, 4, 4) T_world_cam
        T = torch.stack([torch.linalg.inv(pose[:, s]) @ pose[:, self.t] for s in self.sources], dim=1)
        T[..., :3, 3] /= BASELINE_METRES_PER_UNIT
        options = self.options if self.step >= self.warmup else dataclasses.replace(self.options, automask=False)
        return self_supervised_loss(images[:, self.t], images[:, self.sources], disps, T.float(), batch["K"],
                                    net.to_depth, options)


def true_pose_bound(params) -> dict:
    """Part 3: the baseline trained self-supervised exactly as its stage does, but with the true poses."""
    cfg, model, dataset = _as_the_baseline(params)
    loss = TruePoseLoss(cfg)
    run_dir = RUNS / "true_pose"
    minutes = _train(model, loss, dataset, cfg, run_dir, params.seed, runtime=params.runtime,
                     on_step_start=loss.at_step, scheduler_factory=_schedule(cfg))
    return {"steps": cfg.train.max_steps, "batch_size": cfg.train.batch_size, "train_minutes": minutes,
            **_scores(model, run_dir, params, "true_pose_bound")}


def _train(model, loss, dataset, cfg, run_dir: Path, seed: int, **kwargs) -> float:
    """``fit`` into ``run_dir``; the training minutes, measured the first time and kept beside the run."""
    timing = run_dir / "bench_minutes.json"
    if timing.is_file() and (run_dir / WEIGHTS_NAME).is_file():
        return json.loads(timing.read_text())["minutes"]
    start = time.perf_counter()
    fit(model, loss, dataset, cfg.train, run_dir, seed=seed, **kwargs)
    minutes = round((time.perf_counter() - start) / 60, 2)
    timing.write_text(json.dumps({"minutes": minutes, "threads": torch.get_num_threads()}))
    return minutes


def _schedule(cfg):
    decay_at = max(1, round(cfg.lr_decay_at * cfg.train.max_steps))
    return lambda o: torch.optim.lr_scheduler.MultiStepLR(o, milestones=[decay_at], gamma=0.1)


def _scores(model, run_dir: Path, params, name: str) -> dict:
    from safetensors.torch import load_file

    model.load_state_dict(load_file(run_dir / WEIGHTS_NAME))
    model.eval()
    with tempfile.TemporaryDirectory() as tmp:
        metrics = evaluate(DepthModel(family="monodepth2", predict=depth_predictor(model)), params,
                           chapter="ch4", name=name, results=Path(tmp), progress=False)
    return {"all": {k: metrics["all"][k] for k in ("abs_rel", "sq_rel", "rmse", "a1")},
            "static": {k: metrics["static"][k] for k in ("abs_rel", "sq_rel")},
            "dynamic": {k: metrics["dynamic"][k] for k in ("abs_rel", "sq_rel")},
            "ranges_abs_rel": {r: m["abs_rel"] for r, m in metrics["ranges"].items()}}


def run(cfg, timeit) -> dict:
    params = load_params("params.yaml")
    if params.preset != "cpu":
        raise SystemExit(f"ch4_depth_bounds: run it on the cpu preset (params.yaml is {params.preset!r})")
    frames = FramesWithDepth(params.data.root("kitti"), params.data.height, params.data.width)
    index = split_index(frames, TRAIN_SPLIT, CH4)
    committed = Path("results/ch4/metrics/monodepth2.json")
    baseline = json.loads(committed.read_text())["all"]["abs_rel"] if committed.is_file() else math.nan
    return {
        "objective_check": objective_check(params, frames, index),
        "supervised_bound": supervised_bound(params),
        "true_pose_bound": true_pose_bound(params),
        "self_supervised_baseline_abs_rel": baseline,
        "bar_abs_rel": 0.15,
    }
