"""The depth-kit study: which configuration makes the Monodepth2-style model learn the street fastest.

Each configuration below trains the chapter-4 baseline (``depthcast.experiments.ch4.train``) and
logs AbsRel / RMSE / delta<1.25 every 100 steps on 48 frames of the *training* drives with their
dense synthetic GT (the loss never sees depth, and the choice is made on these curves, not on
the test split), next to the same frames scored for a median-scaled constant map. Finished runs
are also scored once on the test split (LiDAR GT, the pipeline's protocol) for the record.

Levers measured (each arm changes one thing against the row it is compared with):

- the world's photometric signal: ``data = smooth`` re-renders the synthetic KITTI with
  ``synth.kitti.texture_detail = 0`` (the look before the street detail textures), into
  ``runs/bench/ch4_convergence/kitti_smooth`` (same seeds: the same streets, other textures);
- the initial output of the depth heads (``initial_sigmoid``): monocular training keeps the
  scale it starts at, and the depth floor sits at half the starting median depth when the
  sigmoid starts at 0.5 (``models.depth_decoder.DepthDecoder``);
- initialisation: ``crops`` (the encoder ``python -m depthcast pretrain`` trains on the object
  crops) or ``scratch``;
- stereo: the other camera as one more source (Monodepth2's MS), its metric baseline fixing the scale;
- learning rate, batch size (at equal samples);
- the depth floor ``min_depth`` of ``D = 1 / (a sigma + b)``, in the network's own units (rows
  ``preset_400*``, at the cpu preset's settings: scratch, batch 4, 400 steps).
Input resolution (96x320) is not measured yet.

Run all: ``python -m depthcast bench ch4_convergence`` (15-30 min per configuration on one
thread; finished runs under ``runs/bench/ch4_convergence/`` are reused, so it resumes).
``DEPTHCAST_CONVERGENCE_ONLY=name`` trains one configuration only (to run two processes side by
side, each on one thread); without it, the configurations not yet in the results JSON are trained. Wall times depend on the load of the machine; every run records its
own seconds per step, and the notebook plots AbsRel against steps and against those minutes.
"""

from __future__ import annotations

import csv
import json
import os
import statistics
import time
from pathlib import Path

from depthcast.config import preset
from depthcast.experiments import ch4
from depthcast.experiments.pretrain import encoder_weights_path

RUNS = Path("runs/bench/ch4_convergence")
SMOOTH_ROOT = RUNS / "kitti_smooth"
BASE = dict(data="detailed", height=64, width=192, encoder="resnet18", lr=2e-4, batch_size=8, precision="fp32",
            init="crops", initial_sigmoid=None, stereo=False, steps=600, lr_decay_at=0.75, automask_warmup=100,
            threads=1, seed=0, min_depth=0.1)
# name -> changes to BASE. Runs stopped early (STOPPED) keep their curves; they were stopped
# once they had answered their question, to give the machine to the pipeline.
CONFIGS = {
    "smooth_world": dict(data="smooth"),
    "detailed_world": dict(),
    "detailed_sigmoid0.1": dict(initial_sigmoid=0.1),
    "detailed_sigmoid0.1_scratch": dict(initial_sigmoid=0.1, init="scratch"),
    "detailed_sigmoid0.1_stereo": dict(initial_sigmoid=0.1, stereo=True),
    "detailed_sigmoid0.1_lr5e-4": dict(initial_sigmoid=0.1, lr=5e-4),
    "detailed_sigmoid0.1_batch4": dict(initial_sigmoid=0.1, batch_size=4, steps=1200),
    # the cpu preset's settings (scratch, batch 4), 400 steps: the depth floor min_depth (in the
    # network's own units, ~1/70 of metres) at 0.1 (~7 m) against 0.01 (~0.7 m)
    "preset_400": dict(init="scratch", batch_size=4, steps=400),
    "preset_400_floor0.01": dict(init="scratch", batch_size=4, steps=400, min_depth=0.01),
    "preset_400_floor0.001": dict(init="scratch", batch_size=4, steps=400, min_depth=0.001),
    "preset_400_floor0.01_lr4e-4": dict(init="scratch", batch_size=4, steps=400, min_depth=0.01, lr=4e-4),
}
STOPPED = {"detailed_sigmoid0.1_stereo": "stopped after step 400: 0.28 against 0.23 without stereo",
           "detailed_sigmoid0.1_lr5e-4": "stopped after step 100: 0.60 against 0.45 at lr 2e-4",
           "detailed_sigmoid0.1_batch4": "stopped after step 600 (2400 samples): 0.24 against 0.25 at batch 8",
           "preset_400_floor0.001": "stopped after step 200: 0.57 against 0.33 at the 0.01 floor",
           "preset_400_floor0.01_lr4e-4": "stopped after step 200: at the constant map (0.466) since step 100"}


def settings(name: str) -> dict:
    return {**BASE, **CONFIGS[name]}


def _smooth_world(params) -> Path:
    """The synthetic KITTI of ``params`` rendered with the smooth look (once; reused)."""
    from depthcast.data.synth.datasets import render_kitti

    if not (SMOOTH_ROOT / "splits" / "eigen" / "test_files.txt").is_file():
        cfg = params.synth.kitti.model_copy(update=dict(texture_detail=0.0))
        render_kitti(cfg, SMOOTH_ROOT, seed=params.synth.seed, workers=params.synth.workers)
    return SMOOTH_ROOT


def configured(name: str):
    c = settings(name)
    params = preset("cpu")
    root = str(_smooth_world(params)) if c["data"] == "smooth" else params.data.kitti_root
    params = params.model_copy(update=dict(seed=c["seed"], data=params.data.model_copy(
        update=dict(height=c["height"], width=c["width"], kitti_root=root))))
    ch = params.ch4
    weights = str(encoder_weights_path(c["encoder"])) if c["init"] == "crops" else None
    cfg = ch.model_copy(update=dict(
        precision=c["precision"], stereo=c["stereo"], lr_decay_at=c["lr_decay_at"],
        automask_warmup=c["automask_warmup"],
        model=ch.model.model_copy(update=dict(encoder=c["encoder"], pose_encoder=c["encoder"],
                                              encoder_weights=weights, pose_weights=weights,
                                              initial_sigmoid=c["initial_sigmoid"], min_depth=c["min_depth"])),
        train=ch.train.model_copy(update=dict(max_steps=c["steps"], lr=c["lr"], batch_size=c["batch_size"],
                                              log_every=25, checkpoint_every=100))))
    runtime = params.runtime.model_copy(update=dict(threads=c["threads"]))
    return params.model_copy(update=dict(ch4=cfg, runtime=runtime)), cfg


def _tsv(path: Path) -> list[tuple[int, float]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return [(int(r["step"]), float(r[path.stem])) for r in csv.DictReader(f, delimiter="\t")]


def _test_score(name: str, params, run: Path) -> dict:
    """The test split, once per finished run (recorded, never used to choose)."""
    path = run / "test_metrics.json"
    if not path.is_file():
        from depthcast.evaluation.depth import evaluate

        res = evaluate(ch4.load_monodepth2(run, params), params, chapter="ch4", name=name,
                       results=run / "evaluation", progress=False)
        path.write_text(json.dumps({k: res.get(k) for k in ("all", "static", "dynamic")}, indent=1))
    return json.loads(path.read_text())


def collect(name: str, params, run: Path) -> dict | None:
    """The run's curves, its seconds per step and, once finished, its test score; None if it has
    not logged anything yet. Seconds per step: the median of the loop's logged rate for runs that
    logged one (before the loop stopped writing measured speed into run folders), else the
    finished run's wall time over its steps (validation included)."""
    metrics = run / "dvclive" / "plots" / "metrics"
    loss = _tsv(metrics / "train" / "loss.tsv")
    if not loss:
        return None
    c = settings(name)
    rates = [v for _, v in _tsv(metrics / "train" / "samples_per_s.tsv")]
    wall = run / "wall_seconds.txt"
    s_per_step = (c["batch_size"] / statistics.median(rates) if rates else
                  float(wall.read_text()) / loss[-1][0] if wall.is_file() else None)
    out = {**c, "loss": loss, "s_per_step": None if s_per_step is None else round(s_per_step, 3)}
    for m in ("abs_rel", "rmse", "a1"):
        out[f"val_{m}"] = _tsv(metrics / "val" / f"{m}.tsv")
    finished = (run / ch4.WEIGHTS_NAME).is_file()
    out["finished"] = finished
    out["note"] = STOPPED.get(name, "")
    out["test"] = _test_score(name, params, run) if finished else None
    return out


def run(cfg, timeit) -> dict:
    only = os.environ.get("DEPTHCAST_CONVERGENCE_ONLY")
    # configurations whose runs are not on this machine keep the curves already on record (and are
    # not trained again unless named in DEPTHCAST_CONVERGENCE_ONLY)
    recorded = Path("results/bench/ch4_convergence.json")
    previous = json.loads(recorded.read_text())["results"]["configs"] if recorded.is_file() else {}
    results = {}
    for name in CONFIGS:
        if (only and name != only) or (not only and name in previous):
            continue
        params, c = configured(name)
        run_dir = RUNS / name
        if name not in STOPPED and not (run_dir / ch4.WEIGHTS_NAME).is_file():
            start = time.perf_counter()
            import torch   # the arm's own thread count (the bench command applied params.yaml's runtime)

            torch.set_num_threads(params.runtime.threads)
            ch4.train(params, cfg=c, run_dir=run_dir, validate_every=100)
            (run_dir / "wall_seconds.txt").write_text(f"{time.perf_counter() - start:.1f}\n")
    for name in CONFIGS:
        if not (RUNS / name).is_dir():
            if name in previous:
                results[name] = previous[name]
            continue
        params, _ = configured(name)
        found = collect(name, params, RUNS / name)
        if found is not None:
            results[name] = found
    reference = ch4.TrainValidation(configured("detailed_world")[0]).constant_reference()
    return {"validation": "48 frames of the training drives, dense synthetic GT, Garg crop, median scaling",
            "timing": "seconds per step (see collect), two runs side by side on the two cores, one thread each",
            "constant_reference": reference, "configs": results}
