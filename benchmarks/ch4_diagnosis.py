"""Chapter 4's diagnosis, the short trainings: one change each against the study's ``ours`` (= A7).

The evaluation-only probes (``python -m depthcast ch4-diagnose MODEL``,
:mod:`depthcast.evaluation.instance_diagnosis`) found the instance pose head predicting the same
object translation, about ten times the true one, for parked and moving objects alike and for
still inputs (every source the target itself): its output does not read the images. Its output
layer starts at PyTorch's random initialisation, so every object starts with a random rigid motion
(~0.02 units, i.e. metres at the chapter's ~480 m per unit) that the 75 steps with instance poses
never undo. Each arm below trains ``ours`` exactly as its stage does (``ch4_instance.train``, the
cpu preset, same seed and steps) with one change, then scores the test split (AbsRel / Sq Rel on
all, static and dynamic points) and runs the probes.

Arms:

- ``zero_instance_motion``: the instance head's output layer starts at zero, so every object
  starts at the identity motion (the rigid model) and moves only as far as the loss asks;
- ``longer_training``: three times the steps (450), so that the head has 375 steps with instance
  poses instead of 75;
- ``no_box_embedding``: the instance tokens without the embedding of their box (an addition of ours);
- ``no_masking``: auto-mask and min-reprojection off (the thesis's chapter-4 objective has
  neither): with them, a pixel that the object pose warps badly can drop out of the loss, and the
  head gets no gradient from it.

Run: ``python -m depthcast bench ch4_diagnosis`` (5-10 minutes per arm on two threads); runs
under ``runs/bench/ch4_diagnosis/`` are reused, ``DEPTHCAST_DIAGNOSIS_ONLY=name`` runs one arm and
keeps the others' recorded rows. The study's own ``ours`` (its stage's metrics and
``results/ch4/diagnosis/ours.json``) is the row each arm is compared with.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors.torch import load_file

from depthcast.config import load_params
from depthcast.evaluation import instance_diagnosis
from depthcast.evaluation.depth import evaluate
from depthcast.experiments import ch4_instance as ci
from depthcast.models.instance_depth import InstanceDepthModel

RUNS = Path("runs/bench/ch4_diagnosis")
MODEL = "ours"


def zero_instance_motion(model: torch.nn.Module) -> None:
    """Identity initial object motions: the instance pose head's output layer at zero."""
    if not isinstance(model, InstanceDepthModel):
        raise TypeError(f"{type(model).__name__} has no instance pose head")
    torch.nn.init.zeros_(model.instance_head.out.weight)
    torch.nn.init.zeros_(model.instance_head.out.bias)


def longer_training(params):
    """Three times the study's steps (450 of batch 4), the warm-ups unchanged: 375 steps with instance poses."""
    inst = params.ch4.instance
    longer = inst.model_copy(update=dict(train=inst.train.model_copy(update=dict(max_steps=3 * inst.train.max_steps))))
    return params.model_copy(update=dict(ch4=params.ch4.model_copy(update=dict(instance=longer))))


def no_masking(params):
    """The thesis's chapter-4 objective: no auto-mask and no min-reprojection (the mean over the sources),
    so that no pixel of an object can leave the loss."""
    loss = params.ch4.loss.model_copy(update=dict(automask=False, min_reprojection=False))
    return params.model_copy(update=dict(ch4=params.ch4.model_copy(update=dict(loss=loss))))


def no_box_embedding(params):
    """The instance tokens without the embedding of their normalised box (not in the thesis): only the
    pooled features and the frame embedding."""
    inst = params.ch4.instance
    ours = dict(inst.ours, instance=dict(inst.ours.get("instance", {}), box_embedding=False))
    return params.model_copy(update=dict(ch4=params.ch4.model_copy(update=dict(
        instance=inst.model_copy(update=dict(ours=ours))))))


# name -> (change of the model after it is built, change of the params); None: unchanged
ARMS = {"zero_instance_motion": (zero_instance_motion, None),
        "longer_training": (None, longer_training),
        "no_masking": (None, no_masking),
        "no_box_embedding": (None, no_box_embedding)}


def _scores(metrics: dict) -> dict:
    return {part: {m: metrics[part][m] for m in ("abs_rel", "sq_rel")} for part in ("all", "static", "dynamic")}


def _train(params, name: str, change) -> Path:
    run_dir = RUNS / name
    if (run_dir / ci.WEIGHTS_NAME).is_file():
        return run_dir
    build = ci.build_model

    def changed_build(cfg, model_name):
        model = build(cfg, model_name)
        if change is not None:
            change(model)
        return model

    ci.build_model = changed_build   # train() builds through the module attribute
    try:
        ci.train(params, MODEL, run_dir=run_dir)
    finally:
        ci.build_model = build
    return run_dir


def run(cfg, timeit) -> dict:
    params = load_params("params.yaml")
    rows = {}
    reference = Path("results/ch4/metrics") / f"{MODEL}.json"
    probes = Path("results/ch4/diagnosis") / f"{MODEL}.json"
    if reference.is_file() and probes.is_file():
        rows["study (" + MODEL + ")"] = {"scores": _scores(json.loads(reference.read_text())),
                                         "probes": json.loads(probes.read_text())}
    only = os.environ.get("DEPTHCAST_DIAGNOSIS_ONLY")
    recorded = Path("results/bench/ch4_diagnosis.json")
    previous = json.loads(recorded.read_text())["results"]["arms"] if recorded.is_file() else {}
    for name, (change_model, change_params) in ARMS.items():
        if only and name != only:
            if name in previous:
                rows[name] = previous[name]
            continue
        arm_params = change_params(params) if change_params else params
        run_dir = _train(arm_params, name, change_model)
        results = run_dir / "evaluation"
        metrics = evaluate(ci.load_trained(run_dir, arm_params), arm_params, chapter="ch4", name=name,
                           results=results, progress=False)
        model = ci.build_model(arm_params.ch4, MODEL)
        model.load_state_dict(load_file(run_dir / ci.WEIGHTS_NAME))
        probes = instance_diagnosis.diagnose(name, arm_params, results=results, progress=False, model=model)
        doc = " ".join((f.__doc__ or "").strip() for f in (change_model, change_params) if f is not None)
        rows[name] = {"scores": _scores(metrics), "probes": probes, "doc": doc}
    return {"model": MODEL, "arms": rows}
