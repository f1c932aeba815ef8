"""Chapter 4's quality bar for instance poses: predicted object motion against the renderer's.

For every left test image of the Eigen split whose neighbours ``t-1``, ``t+1`` exist, the model
sees the target, both sources and the target's instances (the renderer's masks, as in training)
and predicts, per instance and source, the rigid motion ``T_o^i`` that acts on points already
moved into the source camera by the ego pose (eq:iros_warping, the order ``T_o^i T_s_t``).

The true motion in that frame is
:func:`~depthcast.evaluation.instance_snippets.true_object_motion` (the identity for a parked car).
Self-supervised translations have the depth's unknown scale: each
image's predicted translations are multiplied by its depth median ratio (dense GT median over
predicted median, the evaluation's median scaling), so they are in metres.

Reported per instance: the translation error ``|s t_pred - t_gt|`` and that of predicting no
object motion (``|t_gt|``), for moving and for parked instances separately. Written to
``results/ch4/object_poses/<name>.{json,csv}``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from depthcast.claims.bootstrap import bootstrap_mean
from depthcast.depthkit.instances import Instances
from depthcast.errors import UserError
from depthcast.evaluation.depth import item_id
from depthcast.evaluation.instance_snippets import TestSnippets
from depthcast.experiments import ch4_instance as ci
from depthcast.io import atomic_write_json, write_csv
from depthcast.layout import RESULTS, result_dir



def load_model(name: str, params) -> torch.nn.Module:
    """The trained study model ``name`` of ``ch4.object_pose_variants`` (the models with object poses)."""
    names = params.ch4.object_pose_variants
    if name not in names:
        raise UserError(f"object poses: {name!r} is not in ch4.object_pose_variants; choose one of {', '.join(names)}")
    return load_study_model(name, params)


def load_study_model(run: str, params) -> torch.nn.Module:
    """The trained instance-study model of ``runs/ch4/<run>`` (the network, in eval mode)."""
    from safetensors.torch import load_file

    run_dir = ci.RUNS / run
    weights = run_dir / ci.WEIGHTS_NAME
    if not weights.is_file():
        raise FileNotFoundError(f"{weights}: no trained weights (run train_ch4_instance@{run} first)")
    model = ci.build_model(params.ch4, json.loads((run_dir / ci.MODEL_INFO).read_text())["name"])
    model.load_state_dict(load_file(weights))
    return model.eval()


def _predict(model, name: str, batch: dict[str, torch.Tensor], inst: Instances, params) -> tuple[torch.Tensor, torch.Tensor]:
    """``(instance_poses (B, N, S, 4, 4), depth (B, 1, H, W))`` of the model: its family's forward
    pass given the instances (:mod:`depthcast.depthkit.instance`)."""
    t, s_pos = 1, [0, 2]
    images, K = batch["image"], batch["K"]
    family = ci.make_loss(model, params.ch4)
    with torch.no_grad():
        out = family.forward(model, images, K, t, s_pos, ci.SOURCE_IS_EARLIER, inst)
    return out.instance_poses.float(), out.depths[0].float()


def _median_ratio(gt: np.ndarray, pred: np.ndarray, max_depth: float) -> float:
    valid = (gt > 0) & (gt < max_depth)
    return float(np.median(gt[valid]) / np.median(pred[valid])) if valid.any() else float("nan")


def evaluate(name: str, params, results: Path = RESULTS, progress: bool = True) -> dict[str, Any]:
    """Score ``name``'s instance motions on the test split; writes and returns the summary."""
    import cv2

    model = load_model(name, params)
    snippets = TestSnippets(params, "object poses")
    rows: list[dict[str, Any]] = []
    for batch in snippets.batches(f"object poses {name}", progress):
        inst = batch.instances
        poses, depth = _predict(model, name, {"image": batch.images, "K": batch.K}, inst, params)
        for b, e in enumerate(batch.entries):
            gt = snippets.gt_depth(e)
            pred = cv2.resize(depth[b, 0].numpy(), (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_LINEAR)
            scale = _median_ratio(gt, pred, params.eval.max_depth)
            for pair in snippets.pairs(batch, b):
                t_pred = poses[b, pair.n, pair.j, :3, 3].numpy().astype(np.float64) * scale
                t_gt = pair.T_obj[:3, 3]
                rows.append({
                    "item": item_id(e), "track": pair.track, "class": pair.obj["class"], "moving": pair.obj["moving"],
                    "source_offset": pair.offset, "pixels": int(inst.masks[b, pair.n].sum()), "scale": scale,
                    **{f"gt_t{c}": float(v) for c, v in zip("xyz", t_gt)},
                    **{f"pred_t{c}": float(v) for c, v in zip("xyz", t_pred)},
                    "error_m": float(np.linalg.norm(t_pred - t_gt)),
                    "zero_motion_error_m": float(np.linalg.norm(t_gt)),
                })
    table = pd.DataFrame(rows)
    summary: dict[str, Any] = {"model": name, "n_images": len(snippets.entries), "n_pairs": len(table)}
    parts = (("moving", table[table.moving]), ("parked", table[~table.moving])) if len(table) else ()
    for label, part in parts:
        diff = (part.error_m - part.zero_motion_error_m).to_numpy()
        interval = bootstrap_mean(diff) if len(diff) > 1 else None
        summary[label] = {
            "n": int(len(part)),
            "mean_error_m": float(part.error_m.mean()), "median_error_m": float(part.error_m.median()),
            "mean_zero_motion_error_m": float(part.zero_motion_error_m.mean()),
            "median_zero_motion_error_m": float(part.zero_motion_error_m.median()),
            "mean_difference_m": float(diff.mean()) if len(diff) else float("nan"),
            "difference_ci95_m": [interval.low, interval.high] if interval else None,
            "share_better_than_zero": float((diff < 0).mean()) if len(diff) else float("nan"),
        }
    out = result_dir("ch4", "object_poses", results)
    write_csv(out / f"{name}.csv", table)
    atomic_write_json(out / f"{name}.json", summary)
    return summary
