"""Chapter 6's budget: does STDepthFormer learn the street when it trains longer than the cpu preset's steps?

Each configuration below trains one variant of the `cpu` preset for more steps (everything else as
`params.yaml`, the auto-mask warm-up a third of the steps) with ``depthcast.experiments.ch6.train``
and scores its states with ``depthcast.experiments.ch6_evaluation`` on the test split, the
pipeline's protocol, beside the pipeline's own result (``results/ch6/metrics``).

The committed ``results/bench/ch6_budget.json`` was measured before ``ch6.warm_start``, when the
preset trained every variant for 60 steps from scratch and every state sat at the median-scaled
constant (AbsRel ~0.47); its ``abs_rel_at_60_steps`` is that pipeline result. A rerun now measures
warm-started variants (``params.yaml``) and names the pipeline's steps in ``pipeline_steps``.

Run: ``python -m depthcast bench ch6_budget`` (about 14 min on two threads; finished runs under
``runs/bench/ch6_budget/`` are reused, so it resumes). Minutes are wall time of the training on
a machine that may have had other work.
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from depthcast.bench import train_once
from depthcast.config import validate
from depthcast.experiments import ch6, ch6_evaluation
from depthcast.training import WEIGHTS_NAME

RUNS = Path("runs/bench/ch6_budget")
# name -> (variant of ch6.variants, steps)
CONFIGS = {"inference_only_400": ("inference_only", 400), "ours_300": ("ours", 300)}


def configured(steps: int):
    raw = yaml.safe_load(Path("params.yaml").read_text())
    raw["ch6"]["train"].update(max_steps=steps, checkpoint_every=steps, log_every=25)
    return validate(raw)


def configured_steps() -> int:
    return int(yaml.safe_load(Path("params.yaml").read_text())["ch6"]["train"]["max_steps"])


def pipeline_result(variant: str, target: int) -> float | None:
    path = Path("results/ch6/metrics") / variant / f"t{target}.json"
    return round(json.loads(path.read_text())["all"]["abs_rel"], 4) if path.is_file() else None


def run(cfg, timeit) -> dict:
    out = {}
    for name, (variant, steps) in CONFIGS.items():
        params = configured(steps)
        run_dir = RUNS / name
        minutes = train_once(run_dir, lambda: ch6.train(params, variant, run_dir=run_dir), WEIGHTS_NAME)
        scores = ch6_evaluation.evaluate_variant(params, variant, run_dir=run_dir, results=RUNS / f"{name}_results")
        out[name] = {"variant": variant, "steps": steps, "train_minutes": minutes,   # None: trained elsewhere
                     "abs_rel": {f"t{n}": round(r["all"]["abs_rel"], 4) for n, r in scores.items()},
                     "pipeline_steps": configured_steps(),
                     "abs_rel_in_pipeline": {f"t{n}": pipeline_result(variant, n) for n in scores}}
    constant = Path("results/ch4/metrics/train_mean_scaled.json")
    return {"protocol": "KITTI-like test split, LiDAR GT, Garg crop, median scaling (the pipeline's)",
            "median_scaled_constant_abs_rel": (round(json.loads(constant.read_text())["all"]["abs_rel"], 4)
                                               if constant.is_file() else None),
            "configs": out}
